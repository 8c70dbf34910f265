//! `dip profile`: the live pipeline on a short workload, profiled per stage.
//!
//! Setup as `dip demo` (room, SDF bake on the scene backend, the prior through tract). Then
//! a worker thread runs the long-horizon producer ([`super::live::LiveSource`]) into the pose
//! stream's SPSC queue while this thread samples `pose_at` at the display rate (90 Hz by
//! default, real time, sleeping between frames). The first command is the task; an optional
//! second command preempts it a while after its first pose is shown. The run ends when the
//! chunk budget is spent (or every sub-task is done) and the last chunk made is on screen.
//!
//! Output: the profiler's per-stage table (p50/p95/p99/max/mean), chunk throughput against
//! real time, time to first pose of each command, the stream's counters, and into the output
//! folder `dip_profile_trace.json` (Chrome trace) and `dip_profile_histogram.png` (one
//! latency histogram per stage, log10 of microseconds).

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use dip::body::BodyModel;
use dip::motion::pose::{FPS, POSE_DIM};
use dip::task::horizon::{Horizon, HorizonConfig, Outcome};
use dip::task::{SubTask, parse_task};

use super::live::{
    LIVE_QUEUE, LiveChunk, LiveCommands, LiveConfig, LiveSource, LiveStatus, LiveSubTask,
    Submitted, drive,
};
use super::{Profiler, Report, Stage, Unit};
use crate::demo::{DemoError, DemoOptions, ProfiledDenoiser, horizon_config};
pub use crate::demo::{Prepared, prepare};
use crate::gpu::BackendKind;
use crate::plot::{Canvas, PlotError, Series, histogram};
use crate::stream::{PoseState, StreamConfig, StreamError, StreamParts, StreamStats, pose_stream};

/// Settings of `dip profile`.
#[derive(Debug, Clone)]
pub struct ProfileOptions {
    /// Room, model, task, backend, seed, guidance, output folder; `max_chunks` is the
    /// per-sub-task chunk limit.
    pub demo: DemoOptions,
    /// Chunks to make in all.
    pub chunks: usize,
    /// Display rate (Hz) at which `pose_at` is sampled.
    pub display_hz: f64,
    /// A command that preempts the first one (text form), if any.
    pub preempt: Option<String>,
    /// Seconds after the first command's first pose at which the preempting command is issued.
    pub preempt_after: f64,
    /// Wall-clock limit of the streaming part (s).
    pub max_seconds: f64,
}

/// The default preempting command.
pub const DEFAULT_PREEMPT: &str = "walk to bed";

impl Default for ProfileOptions {
    fn default() -> Self {
        Self {
            demo: DemoOptions::default(),
            chunks: 4,
            display_hz: 90.0,
            preempt: Some(DEFAULT_PREEMPT.into()),
            preempt_after: 1.0,
            max_seconds: 300.0,
        }
    }
}

impl ProfileOptions {
    /// Takes the profile-only options out of `args`; returns them (with default demo
    /// options) and the remaining arguments for the demo parser (`--sub-chunks N` is passed
    /// on as the demo's `--chunks N`).
    ///
    /// # Errors
    /// A missing or malformed value, naming the option.
    pub fn parse_extra(args: &[String]) -> Result<(Self, Vec<String>), String> {
        let mut o = Self::default();
        let mut rest = Vec::new();
        let mut it = args.iter();
        fn num<T: std::str::FromStr>(v: Option<&String>, flag: &str) -> Result<T, String> {
            let v = v.ok_or_else(|| format!("{flag} needs a value"))?;
            v.parse()
                .map_err(|_| format!("{flag} {v:?}: expected a number"))
        }
        while let Some(a) = it.next() {
            match a.as_str() {
                "--chunks" => {
                    o.chunks = num(it.next(), a)?;
                    if o.chunks == 0 {
                        return Err("--chunks must be at least 1".into());
                    }
                }
                "--sub-chunks" => {
                    let v: usize = num(it.next(), a)?;
                    rest.push("--chunks".into());
                    rest.push(v.to_string());
                }
                "--hz" => {
                    o.display_hz = num(it.next(), a)?;
                    if !(o.display_hz.is_finite() && (1.0..=2000.0).contains(&o.display_hz)) {
                        return Err("--hz must be within 1..2000".into());
                    }
                }
                "--preempt" => {
                    o.preempt = Some(it.next().ok_or("--preempt needs a value")?.clone())
                }
                "--no-preempt" => o.preempt = None,
                "--preempt-after" => {
                    o.preempt_after = num(it.next(), a)?;
                    if !(o.preempt_after.is_finite() && o.preempt_after >= 0.0) {
                        return Err("--preempt-after must be >= 0 seconds".into());
                    }
                }
                "--max-seconds" => {
                    o.max_seconds = num(it.next(), a)?;
                    if !(o.max_seconds.is_finite() && o.max_seconds > 0.0) {
                        return Err("--max-seconds must be > 0".into());
                    }
                }
                _ => rest.push(a.clone()),
            }
        }
        Ok((o, rest))
    }
}

/// Why `dip profile` could not run.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// Setup failed as the demo's would (model, room, task, backend).
    #[error(transparent)]
    Demo(#[from] DemoError),
    /// The preempting command does not parse.
    #[error("--preempt {text:?}: {source}")]
    Preempt {
        /// The text.
        text: String,
        /// Where and why.
        source: dip::task::TaskParseError,
    },
    /// The pose stream could not be built.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// The producer could not be set up.
    #[error("live producer: {0}")]
    Producer(String),
    /// The worker thread panicked.
    #[error("the producer thread panicked")]
    WorkerPanicked,
    /// An output file could not be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The histogram PNG could not be written.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// A command as the display saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandReport {
    /// Its epoch.
    pub epoch: u64,
    /// Its text.
    pub text: String,
    /// Stream time of submission (s).
    pub submitted: f64,
    /// Seconds from submission to its first chunk being ready for `pose_at` (worker side).
    pub first_ready: Option<f64>,
    /// Seconds from submission to the first display frame showing it.
    pub first_shown: Option<f64>,
}

/// What `dip profile` measured.
#[derive(Debug)]
pub struct ProfileReport {
    /// The scene backend used.
    pub backend: BackendKind,
    /// Why the backend differs from the one asked for, if it does.
    pub backend_note: Option<String>,
    /// Room name and triangle count.
    pub room: (String, usize),
    /// Setup stage wall times.
    pub setup: Vec<(&'static str, Duration)>,
    /// Per-stage percentiles.
    pub report: Report,
    /// Chunks made.
    pub chunks: Vec<LiveChunk>,
    /// Sub-task outcomes.
    pub subtasks: Vec<LiveSubTask>,
    /// Commands issued.
    pub commands: Vec<CommandReport>,
    /// The stream's consumer counters.
    pub stream: StreamStats,
    /// Display frames sampled, of which holding the last frame (underrun or motion ended),
    /// and late by more than one period (the display thread overslept).
    pub display: (u64, u64, u64),
    /// Wall time of the streaming part.
    pub wall: Duration,
    /// Whether it stopped at `max_seconds`.
    pub timed_out: bool,
    /// Producer errors (messages).
    pub errors: Vec<String>,
    /// Chunks abandoned part-way because a newer command came.
    pub abandoned: usize,
    /// The Chrome trace written.
    pub trace: PathBuf,
    /// The histogram PNG written.
    pub histogram: PathBuf,
}

/// Motion made against production time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Throughput {
    /// Seconds of new motion made (new frames / 40).
    pub motion_s: f64,
    /// Seconds spent producing chunks (request to ready, summed).
    pub production_s: f64,
    /// Smallest lead of a continuing chunk: its start minus the time it was ready (s;
    /// negative means it came late), `None` with no continuing chunk.
    pub min_lead_s: Option<f64>,
    /// Seconds of stall (history re-timed because the producer was behind).
    pub stall_s: f64,
}

impl Throughput {
    /// Motion seconds per production second (>= 1 keeps up with real time).
    pub fn real_time_factor(&self) -> f64 {
        if self.production_s > 0.0 {
            self.motion_s / self.production_s
        } else {
            0.0
        }
    }
}

impl ProfileReport {
    /// Chunk throughput against real time.
    pub fn throughput(&self) -> Throughput {
        let motion_s =
            self.chunks.iter().map(|c| c.new_frames).sum::<usize>() as f64 / f64::from(FPS);
        let production_s = self.chunks.iter().map(|c| c.ready - c.requested).sum();
        let min_lead_s = self
            .chunks
            .iter()
            .filter(|c| c.index > 0)
            .map(|c| c.start - c.ready)
            .min_by(f64::total_cmp);
        Throughput {
            motion_s,
            production_s,
            min_lead_s,
            stall_s: self.chunks.iter().map(|c| c.stall).sum(),
        }
    }

    /// The text `dip profile` prints.
    pub fn render(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "room: {} ({} triangles)", self.room.0, self.room.1);
        if let Some(n) = &self.backend_note {
            let _ = writeln!(s, "scene backend: {n}");
        }
        let _ = writeln!(
            s,
            "scene backend: {}",
            match &self.backend {
                BackendKind::Vulkan(name) => format!("Vulkan ({name})"),
                BackendKind::Cpu => "CPU reference".into(),
            }
        );
        let _ = writeln!(s, "\nsetup (wall):");
        for (name, d) in &self.setup {
            let _ = writeln!(s, "  {name:<16} {:>9.1} ms", d.as_secs_f64() * 1e3);
        }
        let _ = writeln!(
            s,
            "\nchunks ({}; made = request to ready; lead = start - ready; resolve, setup, run, \
             metrics in ms, run includes metrics):",
            self.chunks.len()
        );
        let _ = writeln!(
            s,
            "  {:>5} {:>5} {:<20} {:>8} {:>8} {:>9} {:>9} {:>6} {:>7} {:>8} {:>7} {:>8} {:>8}",
            "epoch",
            "index",
            "sub-task",
            "start s",
            "ready s",
            "made ms",
            "lead s",
            "frames",
            "reached",
            "resolve",
            "setup",
            "run",
            "metrics"
        );
        for c in &self.chunks {
            let _ = writeln!(
                s,
                "  {:>5} {:>5} {:<20} {:>8.3} {:>8.3} {:>9.1} {:>9.3} {:>6} {:>7} {:>8.1} {:>7.1} {:>8.1} {:>8.1}",
                c.epoch,
                c.index,
                c.subtask,
                c.start,
                c.ready,
                (c.ready - c.requested) * 1e3,
                c.start - c.ready,
                c.new_frames,
                if c.reached { "yes" } else { "no" },
                ms(c.resolve_time),
                ms(c.setup_time),
                ms(c.horizon_time),
                ms(c.metrics_time),
            );
        }
        let t = self.throughput();
        let _ = writeln!(
            s,
            "\nthroughput: {:.2} s of motion in {:.2} s of production: {:.2}x real time{}; stall {:.2} s",
            t.motion_s,
            t.production_s,
            t.real_time_factor(),
            t.min_lead_s
                .map(|l| format!("; smallest lead {l:.3} s"))
                .unwrap_or_default(),
            t.stall_s
        );
        let _ = writeln!(s, "\ncommands (time to first pose):");
        for c in &self.commands {
            let f =
                |v: Option<f64>| v.map_or("never".to_string(), |v| format!("{:.1} ms", v * 1e3));
            let _ = writeln!(
                s,
                "  {} {:?}: ready for pose_at {}, shown {}",
                c.epoch,
                c.text,
                f(c.first_ready),
                f(c.first_shown)
            );
        }
        if !self.subtasks.is_empty() {
            let _ = writeln!(s, "\nsub-tasks:");
            for t in &self.subtasks {
                let out = match &t.outcome {
                    Some(Outcome::Reached) => "reached".to_string(),
                    Some(Outcome::Failed(why)) => format!("failed: {why}"),
                    None => "preempted".to_string(),
                };
                let _ = writeln!(
                    s,
                    "  {} {:<20} {} chunks, goal {:.3} m, {out}",
                    t.epoch, t.label, t.chunks, t.goal_distance
                );
            }
        }
        let (n, hold, late) = self.display;
        let _ = writeln!(
            s,
            "\nstream: {n} display frames in {:.2} s ({hold} holding, {late} late), {} switches, \
             {} stale chunks dropped, {} rejected, {} abandoned in the making{}",
            self.wall.as_secs_f64(),
            self.stream.switches,
            self.stream.dropped_stale,
            self.stream.rejected_non_finite,
            self.abandoned,
            if self.timed_out {
                "; STOPPED at --max-seconds"
            } else {
                ""
            }
        );
        for e in &self.errors {
            let _ = writeln!(s, "producer error: {e}");
        }
        let _ = writeln!(
            s,
            "\nprofiler (denoise_step, vjp, rewards: per call; fk: one FK+VJP of a chunk; blend, \
             chunk: per chunk; pose_sample: per pose_at; queue_depth: per display frame; \
             first_pose: per command):"
        );
        let _ = write!(s, "{}", self.report);
        let _ = writeln!(s, "\nwrote {}", self.trace.display());
        let _ = writeln!(s, "wrote {}", self.histogram.display());
        s
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn parse(text: &str) -> Result<Vec<SubTask>, DemoError> {
    parse_task(text).map_err(|source| DemoError::Task {
        task: text.into(),
        source,
    })
}

/// Runs `dip profile` (see the module docs).
///
/// # Errors
/// Any [`ProfileError`]: setup as the demo's, a bad preempting command, an unwritable output.
pub fn run_profile(opts: &ProfileOptions) -> Result<ProfileReport, ProfileError> {
    let d = &opts.demo;
    let tasks = parse(&d.task)?;
    let preempt = match &opts.preempt {
        Some(text) => Some((
            text.clone(),
            parse_task(text).map_err(|source| ProfileError::Preempt {
                text: text.clone(),
                source,
            })?,
        )),
        None => None,
    };
    let Prepared {
        room,
        field,
        sched,
        norm,
        den,
        backend_note,
        setup,
    } = prepare(d)?;
    let backend = field.kind().clone();
    let room_info = (room.name.clone(), room.faces.len());

    let prof = Profiler::new(1 << 15);
    let body = BodyModel::embedded();
    let hcfg = HorizonConfig {
        max_chunks: d.max_chunks.max(1),
        ..horizon_config(d)
    };
    let start = Horizon::new(body, hcfg.clone())
        .map_err(|e| ProfileError::Producer(e.to_string()))?
        .standing_pose(room.start.0, room.floor, room.start.1);
    let mut rest = [0.0f32; POSE_DIM];
    rest.copy_from_slice(&start);
    let StreamParts {
        mut producer,
        mut stream,
        mut errors,
        epoch,
    } = pose_stream::<LIVE_QUEUE>(StreamConfig {
        rest_pose: rest,
        ..StreamConfig::default()
    })?;
    let clock = crate::stream::MonotonicClock::new();
    let commands = LiveCommands::new(epoch, clock);
    let mut source = LiveSource::new(
        ProfiledDenoiser::new(den, &prof),
        &sched,
        &norm,
        &field,
        room,
        body,
        &start,
        LiveConfig {
            horizon: hcfg,
            chunk_budget: opts.chunks,
            ..LiveConfig::default()
        },
        &prof,
        &commands,
    )
    .map_err(ProfileError::Producer)?;
    let status = LiveStatus::default();

    let mut display = Display::new(&prof, opts.display_hz);
    let t_wall = Instant::now();
    let worker_ok = std::thread::scope(|s| {
        let worker = s.spawn(|| drive(&mut producer, &mut source, &clock, &status));
        let mut issued: Vec<(Submitted, String)> = vec![(commands.submit(tasks), d.task.clone())];
        let mut preempt = preempt;
        let mut codes = 0usize;
        loop {
            let t = display.wait(&clock);
            display.frame(&mut stream, t);
            for (sub, _) in &issued {
                display.note_first_pose(&stream, sub, &clock);
            }
            // The preempting command, a while after the first command is on screen.
            if let (Some(shown), Some(_)) = (display.first_shown(issued[0].0.epoch), &preempt) {
                if t >= issued[0].0.at + shown + opts.preempt_after {
                    if let Some((text, tasks)) = preempt.take() {
                        issued.push((commands.submit(tasks), text));
                    }
                }
            }
            while errors.poll().is_some() {
                codes += 1;
            }
            // A preemption still to come (it comes once the first command is shown).
            let waiting = preempt.is_some() && display.first_shown(issued[0].0.epoch).is_some();
            if status.done_epoch() == commands.current() && !waiting && stream.queued() == 0 {
                break;
            }
            if t_wall.elapsed().as_secs_f64() > opts.max_seconds {
                display.timed_out = true;
                break;
            }
        }
        status.stop();
        let ok = worker.join().is_ok();
        (ok, issued, codes)
    });
    let wall = t_wall.elapsed();
    let (ok, issued, _codes) = worker_ok;
    if !ok {
        return Err(ProfileError::WorkerPanicked);
    }
    let commands_out = issued
        .iter()
        .map(|(sub, text)| CommandReport {
            epoch: sub.epoch,
            text: text.clone(),
            submitted: sub.at,
            first_ready: source
                .first_chunks
                .iter()
                .find(|f| f.0 == sub.epoch && f.2.is_finite())
                .map(|f| f.2 - f.1),
            first_shown: display.first_shown(sub.epoch),
        })
        .collect();

    std::fs::create_dir_all(&d.out).map_err(|e| ProfileError::Io {
        path: d.out.clone(),
        source: e,
    })?;
    let trace = d.out.join("dip_profile_trace.json");
    let io = |p: &PathBuf| {
        let p = p.clone();
        move |source| ProfileError::Io { path: p, source }
    };
    let f = std::fs::File::create(&trace).map_err(io(&trace))?;
    let mut w = std::io::BufWriter::new(f);
    prof.write_chrome_trace(&mut w).map_err(io(&trace))?;
    std::io::Write::flush(&mut w).map_err(io(&trace))?;
    let hist = d.out.join("dip_profile_histogram.png");
    histogram_png(&prof).save_png(&hist)?;

    Ok(ProfileReport {
        backend,
        backend_note,
        room: room_info,
        setup,
        report: prof.report(),
        chunks: std::mem::take(&mut source.chunks),
        subtasks: std::mem::take(&mut source.subtasks),
        commands: commands_out,
        stream: stream.stats(),
        display: (display.frames, display.holding, display.late),
        wall,
        timed_out: display.timed_out,
        errors: std::mem::take(&mut source.errors),
        abandoned: source.abandoned,
        trace,
        histogram: hist,
    })
}

/// The display side: a frame clock at `hz`, `pose_at` timed per frame, queue depth, and the
/// first frame showing each command. Allocates nothing per frame.
#[derive(Debug)]
pub struct Display<'a> {
    prof: &'a Profiler,
    period: f64,
    next: Option<f64>,
    pose: [f32; POSE_DIM],
    /// `(epoch, seconds from submission to the first frame showing it)`, for up to 8 commands.
    shown: [(u64, f64); 8],
    /// Frames sampled.
    pub frames: u64,
    /// Frames holding the last pose of the motion.
    pub holding: u64,
    /// Frames that started more than one period late.
    pub late: u64,
    /// Set when the run hit its time limit.
    pub timed_out: bool,
}

impl<'a> Display<'a> {
    /// A display sampling at `hz`, recording into `prof`.
    pub fn new(prof: &'a Profiler, hz: f64) -> Self {
        Self {
            prof,
            period: 1.0 / hz,
            next: None,
            pose: [0.0; POSE_DIM],
            shown: [(0, f64::NAN); 8],
            frames: 0,
            holding: 0,
            late: 0,
            timed_out: false,
        }
    }

    /// Sleeps until the next frame time and returns it (stream clock); a frame more than one
    /// period late is counted and the frame clock restarts from now.
    pub fn wait(&mut self, clock: &crate::stream::MonotonicClock) -> f64 {
        let now = clock.now();
        let next = match self.next {
            None => now,
            Some(t) => t + self.period,
        };
        let next = if now > next + self.period {
            self.late += 1;
            now
        } else {
            if next > now {
                std::thread::sleep(Duration::from_secs_f64(next - now));
            }
            next
        };
        self.next = Some(next);
        next
    }

    /// Samples the stream at display time `t` (timed as [`Stage::PoseSample`]) and records the
    /// queue depth.
    pub fn frame<const N: usize>(
        &mut self,
        stream: &mut crate::stream::PoseStream<N>,
        t: f64,
    ) -> PoseState {
        let pose = &mut self.pose;
        let state = self
            .prof
            .time(Stage::PoseSample, || stream.pose_at(t, pose));
        self.prof.record(Stage::QueueDepth, stream.queued() as u64);
        self.frames += 1;
        if state == PoseState::Holding {
            self.holding += 1;
        }
        state
    }

    /// The last pose sampled.
    pub fn pose(&self) -> &[f32; POSE_DIM] {
        &self.pose
    }

    /// Records [`Stage::FirstPose`] the first time the stream shows `sub`'s epoch.
    pub fn note_first_pose<const N: usize>(
        &mut self,
        stream: &crate::stream::PoseStream<N>,
        sub: &Submitted,
        clock: &crate::stream::MonotonicClock,
    ) {
        if stream.displayed_epoch() != Some(sub.epoch) || self.first_shown(sub.epoch).is_some() {
            return;
        }
        let Some(slot) = self.shown.iter_mut().find(|s| s.1.is_nan()) else {
            return;
        };
        let now = Instant::now();
        *slot = (sub.epoch, clock.at(now) - sub.at);
        let start = self.prof.ns_at(sub.instant);
        self.prof.record_span(
            Stage::FirstPose,
            start,
            self.prof.ns_at(now).saturating_sub(start),
        );
    }

    /// Seconds from submission to the first frame showing `epoch`, once shown.
    pub fn first_shown(&self, epoch: u64) -> Option<f64> {
        self.shown
            .iter()
            .find(|s| s.0 == epoch && !s.1.is_nan())
            .map(|s| s.1)
    }
}

const PANEL_W: usize = 720;
const PANEL_H: usize = 420;

/// One histogram panel per stage with values: log10 of microseconds for times, the plain
/// count for the queue depth; two panels per row.
pub fn histogram_png(prof: &Profiler) -> Canvas {
    let mut panels = Vec::new();
    for stage in Stage::ALL {
        let h = prof.histogram(stage);
        if h.count() == 0 {
            continue;
        }
        let unit = stage.unit();
        let mut values = Vec::with_capacity(h.count().min(1 << 20) as usize);
        for (lo, hi, n) in h.buckets() {
            let mid = lo as f64 + (hi - lo) as f64 / 2.0;
            let v = match unit {
                Unit::Nanos => (mid.max(1.0) / 1e3).log10(),
                Unit::Count => mid,
            };
            values.extend(std::iter::repeat_n(v, n as usize));
        }
        let (mut lo, mut hi) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let (bins, label) = match unit {
            Unit::Nanos => {
                lo = lo.floor();
                hi = hi.ceil().max(lo + 1.0);
                (48, "LOG10 MICROSECONDS")
            }
            Unit::Count => {
                lo = 0.0;
                hi = hi.max(1.0) + 1.0;
                (hi as usize, "CHUNKS QUEUED")
            }
        };
        let title = format!(
            "{} N {}",
            stage.name().replace('_', " ").to_uppercase(),
            h.count()
        );
        let series = Series {
            label: String::new(),
            values,
        };
        panels.push(histogram(&title, label, &[series], bins, lo, hi));
    }
    let cols = 2;
    let rows = panels.len().div_ceil(cols).max(1);
    let mut c = Canvas::new(cols * PANEL_W, rows * PANEL_H);
    for (i, p) in panels.iter().enumerate() {
        let (ox, oy) = ((i % cols) * PANEL_W, (i / cols) * PANEL_H);
        for y in 0..p.height.min(PANEL_H) {
            let src = &p.rgb[3 * y * p.width..3 * (y * p.width + p.width.min(PANEL_W))];
            let d0 = 3 * ((oy + y) * c.width + ox);
            c.rgb[d0..d0 + src.len()].copy_from_slice(src);
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn profile_options_are_taken_out_and_the_rest_passed_on() {
        let (o, rest) = ProfileOptions::parse_extra(&args(&[
            "--chunks",
            "7",
            "--hz",
            "72",
            "--room",
            "box",
            "--sub-chunks",
            "2",
            "--no-preempt",
        ]))
        .expect("parses");
        assert_eq!((o.chunks, o.display_hz, o.preempt), (7, 72.0, None));
        assert_eq!(rest, args(&["--room", "box", "--chunks", "2"]));
        let (o, _) =
            ProfileOptions::parse_extra(&args(&["--preempt", "sit on sofa"])).expect("parses");
        assert_eq!(o.preempt.as_deref(), Some("sit on sofa"));
    }

    #[test]
    fn malformed_profile_options_name_the_option() {
        for (bad, flag) in [
            (&["--chunks", "0"][..], "--chunks"),
            (&["--chunks", "x"][..], "--chunks"),
            (&["--hz"][..], "--hz"),
            (&["--hz", "0"][..], "--hz"),
            (&["--preempt"][..], "--preempt"),
            (&["--preempt-after", "-1"][..], "--preempt-after"),
            (&["--max-seconds", "nan"][..], "--max-seconds"),
            (&["--sub-chunks", "two"][..], "--sub-chunks"),
        ] {
            let e = ProfileOptions::parse_extra(&args(bad)).expect_err("rejected");
            assert!(e.contains(flag), "{bad:?}: {e}");
        }
    }
}
