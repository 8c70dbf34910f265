//! A streaming BVH (Biovision Hierarchy) reader.
//!
//! The reader consumes any [`BufRead`] one line at a time: the `HIERARCHY` section is
//! tokenised (any layout of tokens over lines is accepted), the `MOTION` section is read
//! one frame per line. Nothing is ever indexed or allocated from an untrusted size without
//! a cap ([`BvhLimits`]), so hostile input gives an error, never a panic or an OOM.
//!
//! Every error names the file (or `<memory>`) and the 1-based line where it was found.
//!
//! Conventions kept from the file, unchanged: units (CMU: about 5.6 cm, multiply by
//! 0.056444 for metres), axes (y up for CMU), Euler angles in degrees, channel order as
//! listed. See [`super::euler`] for rotations and forward kinematics.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

use glam::Vec3;

/// The name used in errors for input that does not come from a file.
pub const MEMORY_SOURCE: &str = "<memory>";

/// One BVH channel: a translation or a rotation (in degrees) about one axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Translation along x.
    Xposition,
    /// Translation along y.
    Yposition,
    /// Translation along z.
    Zposition,
    /// Rotation about x, in degrees.
    Xrotation,
    /// Rotation about y, in degrees.
    Yrotation,
    /// Rotation about z, in degrees.
    Zrotation,
}

impl Channel {
    /// Parses a channel name as written in BVH files (ASCII case is ignored).
    pub fn from_name(name: &str) -> Option<Channel> {
        const NAMES: [(&str, Channel); 6] = [
            ("Xposition", Channel::Xposition),
            ("Yposition", Channel::Yposition),
            ("Zposition", Channel::Zposition),
            ("Xrotation", Channel::Xrotation),
            ("Yrotation", Channel::Yrotation),
            ("Zrotation", Channel::Zrotation),
        ];
        NAMES
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|&(_, c)| c)
    }

    /// The canonical BVH name of the channel.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }

    /// True for the three rotation channels.
    pub fn is_rotation(self) -> bool {
        matches!(
            self,
            Channel::Xrotation | Channel::Yrotation | Channel::Zrotation
        )
    }

    /// The unit axis of the channel (x, y or z).
    pub fn axis(self) -> Vec3 {
        match self {
            Channel::Xposition | Channel::Xrotation => Vec3::X,
            Channel::Yposition | Channel::Yrotation => Vec3::Y,
            Channel::Zposition | Channel::Zrotation => Vec3::Z,
        }
    }
}

/// One joint of the BVH hierarchy.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Joint name as written after `ROOT`/`JOINT` (words joined by one space).
    pub name: String,
    /// Index of the parent joint; `None` for a root. Always smaller than the joint's own index.
    pub parent: Option<usize>,
    /// `OFFSET` from the parent joint, in file units.
    pub offset: Vec3,
    /// The joint's channels in file order.
    pub channels: Vec<Channel>,
    /// Index of the joint's first channel within a frame's values.
    pub first_channel: usize,
    /// `End Site` offset (from this joint), if the joint has one.
    pub end_site: Option<Vec3>,
}

/// Caps on sizes read from untrusted input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BvhLimits {
    /// Most joints in the hierarchy (End Sites not counted).
    pub max_joints: usize,
    /// Most frames the `Frames:` line may declare.
    pub max_frames: usize,
    /// Most values in total (frames x channels).
    pub max_values: usize,
    /// Longest line in bytes.
    pub max_line_bytes: usize,
}

impl Default for BvhLimits {
    fn default() -> Self {
        // CMU's longest clips have ~25k frames of 96 channels (2.4M values, 800-byte lines).
        BvhLimits {
            max_joints: 1024,
            max_frames: 2_000_000,
            max_values: 64 * 1024 * 1024,
            max_line_bytes: 1 << 20,
        }
    }
}

/// Errors from reading a BVH file. Every variant names the file and the 1-based line.
#[derive(Debug, thiserror::Error)]
pub enum BvhError {
    /// The underlying reader failed.
    #[error("{file}:{line}: I/O error: {source}")]
    Io {
        /// File name or `<memory>`.
        file: String,
        /// Line being read when the error happened.
        line: usize,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The file ends too early (inside the hierarchy, the motion header, or the frames).
    #[error("{file}:{line}: truncated file: {what}")]
    Truncated {
        /// File name or `<memory>`.
        file: String,
        /// Last line of the file.
        line: usize,
        /// What was missing.
        what: String,
    },
    /// A frame line does not have one value per channel.
    #[error(
        "{file}:{line}: frame {frame} (0-based) has {found} values, expected {expected} (one per channel)"
    )]
    ChannelCount {
        /// File name or `<memory>`.
        file: String,
        /// The frame's line.
        line: usize,
        /// 0-based frame index.
        frame: usize,
        /// Values found on the line.
        found: usize,
        /// Channels declared by the hierarchy.
        expected: usize,
    },
    /// A `CHANNELS` list names something that is not a BVH channel.
    #[error(
        "{file}:{line}: unknown channel name '{name}' (expected Xposition, Yposition, Zposition, Xrotation, Yrotation or Zrotation)"
    )]
    UnknownChannel {
        /// File name or `<memory>`.
        file: String,
        /// Line of the name.
        line: usize,
        /// The unknown name.
        name: String,
    },
    /// A value is NaN or infinite (or overflows f32).
    #[error("{file}:{line}: non-finite value '{token}' in {context}")]
    NonFinite {
        /// File name or `<memory>`.
        file: String,
        /// Line of the value.
        line: usize,
        /// The token as written.
        token: String,
        /// Where the value was (OFFSET, frame n channel k, ...).
        context: String,
    },
    /// A token that should be a number is not one.
    #[error("{file}:{line}: expected a number in {context}, found '{token}'")]
    NotANumber {
        /// File name or `<memory>`.
        file: String,
        /// Line of the token.
        line: usize,
        /// The token as written.
        token: String,
        /// Where the number was expected.
        context: String,
    },
    /// A `CHANNELS` count is not an integer in 0..=6 or does not match the names listed.
    #[error("{file}:{line}: bad CHANNELS count: {detail}")]
    BadChannelCount {
        /// File name or `<memory>`.
        file: String,
        /// Line of the `CHANNELS` statement.
        line: usize,
        /// What is wrong.
        detail: String,
    },
    /// A `{` or `}` is missing or unexpected.
    #[error("{file}:{line}: unbalanced braces: {detail}")]
    UnbalancedBraces {
        /// File name or `<memory>`.
        file: String,
        /// Line where the imbalance was seen.
        line: usize,
        /// What is wrong.
        detail: String,
    },
    /// The hierarchy is complete but no `MOTION` section follows.
    #[error("{file}:{line}: missing MOTION section after the hierarchy")]
    MissingMotion {
        /// File name or `<memory>`.
        file: String,
        /// Last line of the file, or the line of the token found instead.
        line: usize,
    },
    /// `Frame Time:` is zero or negative.
    #[error("{file}:{line}: frame time must be positive, found {value}")]
    BadFrameTime {
        /// File name or `<memory>`.
        file: String,
        /// Line of `Frame Time:`.
        line: usize,
        /// The value as written.
        value: String,
    },
    /// `Frames:` is not a non-negative integer.
    #[error("{file}:{line}: frame count must be a non-negative integer, found '{token}'")]
    BadFrameCount {
        /// File name or `<memory>`.
        file: String,
        /// Line of `Frames:`.
        line: usize,
        /// The token as written.
        token: String,
    },
    /// A size exceeds [`BvhLimits`].
    #[error("{file}:{line}: {what} {value} exceeds the limit of {limit}")]
    TooLarge {
        /// File name or `<memory>`.
        file: String,
        /// Line where the size was read.
        line: usize,
        /// Which size.
        what: &'static str,
        /// The size found (a lower bound where reading stopped early).
        value: u64,
        /// The limit.
        limit: u64,
    },
    /// More non-blank lines follow the declared number of frames.
    #[error("{file}:{line}: data after the {declared} frames declared by 'Frames:'")]
    TrailingData {
        /// File name or `<memory>`.
        file: String,
        /// First extra line.
        line: usize,
        /// Frames declared.
        declared: usize,
    },
    /// Any other structural error (unexpected keyword, missing OFFSET, duplicate channel...).
    #[error("{file}:{line}: {detail}")]
    Syntax {
        /// File name or `<memory>`.
        file: String,
        /// Line of the offending token.
        line: usize,
        /// What was expected and what was found.
        detail: String,
    },
}

impl BvhError {
    /// The file name carried by the error (`<memory>` for in-memory input).
    pub fn file(&self) -> &str {
        match self {
            BvhError::Io { file, .. }
            | BvhError::Truncated { file, .. }
            | BvhError::ChannelCount { file, .. }
            | BvhError::UnknownChannel { file, .. }
            | BvhError::NonFinite { file, .. }
            | BvhError::NotANumber { file, .. }
            | BvhError::BadChannelCount { file, .. }
            | BvhError::UnbalancedBraces { file, .. }
            | BvhError::MissingMotion { file, .. }
            | BvhError::BadFrameTime { file, .. }
            | BvhError::BadFrameCount { file, .. }
            | BvhError::TooLarge { file, .. }
            | BvhError::TrailingData { file, .. }
            | BvhError::Syntax { file, .. } => file,
        }
    }

    /// The 1-based line number carried by the error.
    pub fn line(&self) -> usize {
        match self {
            BvhError::Io { line, .. }
            | BvhError::Truncated { line, .. }
            | BvhError::ChannelCount { line, .. }
            | BvhError::UnknownChannel { line, .. }
            | BvhError::NonFinite { line, .. }
            | BvhError::NotANumber { line, .. }
            | BvhError::BadChannelCount { line, .. }
            | BvhError::UnbalancedBraces { line, .. }
            | BvhError::MissingMotion { line, .. }
            | BvhError::BadFrameTime { line, .. }
            | BvhError::BadFrameCount { line, .. }
            | BvhError::TooLarge { line, .. }
            | BvhError::TrailingData { line, .. }
            | BvhError::Syntax { line, .. } => *line,
        }
    }
}

type Result<T> = std::result::Result<T, BvhError>;

/// Reads lines of bytes with a length cap, counting 1-based line numbers.
struct LineReader<R> {
    inner: R,
    buf: Vec<u8>,
    line: usize,
    max_line: usize,
    file: String,
}

impl<R: BufRead> LineReader<R> {
    /// Reads the next line (without `\n` / `\r\n`) into `self.buf`; `false` at end of input.
    fn next_line(&mut self) -> Result<bool> {
        self.buf.clear();
        let mut got_any = false;
        loop {
            let avail = match self.inner.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(source) => {
                    return Err(BvhError::Io {
                        file: self.file.clone(),
                        line: self.line + 1,
                        source,
                    });
                }
            };
            if avail.is_empty() {
                if !got_any {
                    return Ok(false);
                }
                break;
            }
            got_any = true;
            let (take, consume, done) = match avail.iter().position(|&b| b == b'\n') {
                Some(i) => (i, i + 1, true),
                None => (avail.len(), avail.len(), false),
            };
            if self.buf.len() + take > self.max_line {
                return Err(BvhError::TooLarge {
                    file: self.file.clone(),
                    line: self.line + 1,
                    what: "line length in bytes",
                    value: (self.buf.len() + take) as u64,
                    limit: self.max_line as u64,
                });
            }
            self.buf.extend_from_slice(&avail[..take]);
            self.inner.consume(consume);
            if done {
                break;
            }
        }
        self.line += 1;
        if self.buf.last() == Some(&b'\r') {
            self.buf.pop();
        }
        if self.line == 1 && self.buf.starts_with(&[0xEF, 0xBB, 0xBF]) {
            self.buf.drain(..3);
        }
        Ok(true)
    }
}

/// Byte ranges of the whitespace-separated tokens of `line`.
fn token_ranges(line: &[u8], out: &mut Vec<(usize, usize)>) {
    out.clear();
    let mut i = 0;
    while i < line.len() {
        while i < line.len() && line[i].is_ascii_whitespace() {
            i += 1;
        }
        let start = i;
        while i < line.len() && !line[i].is_ascii_whitespace() {
            i += 1;
        }
        if i > start {
            out.push((start, i));
        }
    }
}

/// A hierarchy token with its line.
struct Tok {
    text: String,
    line: usize,
}

/// Tokeniser for the hierarchy and the motion header, on top of [`LineReader`].
struct Lexer<R> {
    lines: LineReader<R>,
    toks: Vec<(usize, usize)>,
    pos: usize,
}

impl<R: BufRead> Lexer<R> {
    /// Makes sure a token is available on the current or a following line; `false` at EOF.
    fn fill(&mut self) -> Result<bool> {
        while self.pos >= self.toks.len() {
            if !self.lines.next_line()? {
                return Ok(false);
            }
            token_ranges(&self.lines.buf, &mut self.toks);
            self.pos = 0;
        }
        Ok(true)
    }

    fn next(&mut self) -> Result<Option<Tok>> {
        if !self.fill()? {
            return Ok(None);
        }
        let (a, b) = self.toks[self.pos];
        self.pos += 1;
        Ok(Some(Tok {
            text: String::from_utf8_lossy(&self.lines.buf[a..b]).into_owned(),
            line: self.lines.line,
        }))
    }

    /// The next token if it is on the current line, without consuming it.
    fn peek_same_line(&self) -> Option<&[u8]> {
        self.toks.get(self.pos).map(|&(a, b)| &self.lines.buf[a..b])
    }

    /// Consumes and returns the remaining tokens of the current line.
    fn rest_of_line(&mut self) -> Vec<String> {
        let mut v = Vec::new();
        while let Some(&(a, b)) = self.toks.get(self.pos) {
            v.push(String::from_utf8_lossy(&self.lines.buf[a..b]).into_owned());
            self.pos += 1;
        }
        v
    }

    fn line(&self) -> usize {
        self.lines.line.max(1)
    }

    fn file(&self) -> String {
        self.lines.file.clone()
    }
}

fn is_keyword(t: &str) -> bool {
    matches!(
        t,
        "{" | "}" | "ROOT" | "JOINT" | "End" | "OFFSET" | "CHANNELS" | "MOTION" | "HIERARCHY"
    )
}

/// Parses a finite f32 token, with errors naming `context`.
fn parse_value(tok: &[u8], file: &str, line: usize, context: &dyn Fn() -> String) -> Result<f32> {
    match std::str::from_utf8(tok)
        .ok()
        .and_then(|s| s.parse::<f32>().ok())
    {
        Some(v) if v.is_finite() => Ok(v),
        Some(_) => Err(BvhError::NonFinite {
            file: file.to_owned(),
            line,
            token: String::from_utf8_lossy(tok).into_owned(),
            context: context(),
        }),
        None => Err(BvhError::NotANumber {
            file: file.to_owned(),
            line,
            token: String::from_utf8_lossy(tok).into_owned(),
            context: context(),
        }),
    }
}

/// The hierarchy and motion header of a BVH file.
#[derive(Clone, Debug, PartialEq)]
pub struct BvhHeader {
    source: String,
    joints: Vec<Joint>,
    n_channels: usize,
    n_frames: usize,
    frame_time: f32,
}

impl BvhHeader {
    /// The file name (or `<memory>`) the data came from.
    pub fn source(&self) -> &str {
        &self.source
    }
    /// The joints in file (depth-first) order; parents come before children.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }
    /// Total channels per frame.
    pub fn n_channels(&self) -> usize {
        self.n_channels
    }
    /// Frames declared by `Frames:`.
    pub fn n_frames(&self) -> usize {
        self.n_frames
    }
    /// Seconds per frame (`Frame Time:`), always finite and positive.
    pub fn frame_time(&self) -> f32 {
        self.frame_time
    }
    /// Index of the joint with this name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }
}

/// Streaming reader: parses the header on construction, then yields one frame at a time.
#[derive(Debug)]
pub struct BvhReader<R> {
    lexer: Lexer<R>,
    header: BvhHeader,
    frame: Vec<f32>,
    frames_read: usize,
    finished: bool,
}

impl<R> std::fmt::Debug for Lexer<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Lexer")
            .field("file", &self.lines.file)
            .field("line", &self.lines.line)
            .finish()
    }
}

impl<R: BufRead> BvhReader<R> {
    /// Reads the hierarchy and the motion header from `reader`; `source` names it in errors.
    pub fn new(reader: R, source: &str) -> Result<Self> {
        Self::with_limits(reader, source, BvhLimits::default())
    }

    /// As [`BvhReader::new`], with explicit size caps.
    pub fn with_limits(reader: R, source: &str, limits: BvhLimits) -> Result<Self> {
        let mut lexer = Lexer {
            lines: LineReader {
                inner: reader,
                buf: Vec::new(),
                line: 0,
                max_line: limits.max_line_bytes,
                file: source.to_owned(),
            },
            toks: Vec::new(),
            pos: 0,
        };
        let joints = parse_hierarchy(&mut lexer, &limits)?;
        let n_channels = joints.iter().map(|j| j.channels.len()).sum();
        let (n_frames, frame_time) = parse_motion_header(&mut lexer, &limits, n_channels)?;
        Ok(BvhReader {
            lexer,
            header: BvhHeader {
                source: source.to_owned(),
                joints,
                n_channels,
                n_frames,
                frame_time,
            },
            frame: vec![0.0; n_channels],
            frames_read: 0,
            finished: false,
        })
    }

    /// The parsed hierarchy and motion header.
    pub fn header(&self) -> &BvhHeader {
        &self.header
    }

    /// Reads the next frame (one value per channel). `Ok(None)` after the last declared
    /// frame, once the rest of the input has been checked to be blank.
    pub fn next_frame(&mut self) -> Result<Option<&[f32]>> {
        if self.finished {
            return Ok(None);
        }
        let file = &self.header.source;
        let lines = &mut self.lexer.lines;
        if self.frames_read == self.header.n_frames {
            // Anything but blank lines after the declared frames is an error.
            while lines.next_line()? {
                if lines.buf.iter().any(|b| !b.is_ascii_whitespace()) {
                    return Err(BvhError::TrailingData {
                        file: file.clone(),
                        line: lines.line,
                        declared: self.header.n_frames,
                    });
                }
            }
            self.finished = true;
            return Ok(None);
        }
        let frame = self.frames_read;
        loop {
            if !lines.next_line()? {
                return Err(BvhError::Truncated {
                    file: file.clone(),
                    line: lines.line.max(1),
                    what: format!(
                        "'Frames:' declares {} frames but the file ends after {} frames",
                        self.header.n_frames, frame
                    ),
                });
            }
            if lines.buf.iter().any(|b| !b.is_ascii_whitespace()) {
                break;
            }
        }
        let expected = self.header.n_channels;
        let line = lines.line;
        let mut found = 0usize;
        for tok in lines
            .buf
            .split(|b| b.is_ascii_whitespace())
            .filter(|t| !t.is_empty())
        {
            if let Some(slot) = self.frame.get_mut(found) {
                let k = found;
                *slot = parse_value(tok, file, line, &|| {
                    format!("frame {frame} (0-based), value {} of {expected}", k + 1)
                })?;
            }
            found += 1;
        }
        if found != expected {
            return Err(BvhError::ChannelCount {
                file: file.clone(),
                line,
                frame,
                found,
                expected,
            });
        }
        self.frames_read += 1;
        Ok(Some(&self.frame))
    }
}

/// Parses `HIERARCHY` up to and including the `MOTION` keyword.
fn parse_hierarchy<R: BufRead>(lx: &mut Lexer<R>, limits: &BvhLimits) -> Result<Vec<Joint>> {
    let file = lx.file();
    match lx.next()? {
        Some(t) if t.text == "HIERARCHY" => {}
        Some(t) => {
            return Err(BvhError::Syntax {
                file,
                line: t.line,
                detail: format!(
                    "expected 'HIERARCHY' at the start of the file, found '{}'",
                    t.text
                ),
            });
        }
        None => {
            return Err(BvhError::Truncated {
                file,
                line: lx.line(),
                what: "empty file (expected 'HIERARCHY')".into(),
            });
        }
    }
    let mut joints: Vec<Joint> = Vec::new();
    loop {
        match lx.next()? {
            Some(t) if t.text == "ROOT" => parse_joint_tree(lx, limits, &mut joints, t.line)?,
            Some(t) if t.text == "MOTION" => {
                if joints.is_empty() {
                    return Err(BvhError::Syntax {
                        file,
                        line: t.line,
                        detail: "the hierarchy has no ROOT joint".into(),
                    });
                }
                return Ok(joints);
            }
            Some(t) if t.text == "}" => {
                return Err(BvhError::UnbalancedBraces {
                    file,
                    line: t.line,
                    detail: "'}' without a matching '{'".into(),
                });
            }
            Some(t) if joints.is_empty() => {
                return Err(BvhError::Syntax {
                    file,
                    line: t.line,
                    detail: format!("expected 'ROOT', found '{}'", t.text),
                });
            }
            Some(t) => {
                return Err(BvhError::MissingMotion { file, line: t.line });
            }
            None if joints.is_empty() => {
                return Err(BvhError::Truncated {
                    file,
                    line: lx.line(),
                    what: "the hierarchy has no ROOT joint".into(),
                });
            }
            None => {
                return Err(BvhError::MissingMotion {
                    file,
                    line: lx.line(),
                });
            }
        }
    }
}

/// Reads a joint name (rest of the keyword's line) and its opening brace.
fn joint_header<R: BufRead>(lx: &mut Lexer<R>, keyword: &str, kw_line: usize) -> Result<String> {
    let file = lx.file();
    let mut words = if lx.line() == kw_line {
        lx.rest_of_line()
    } else {
        Vec::new()
    };
    let brace_on_line = words.last().is_some_and(|w| w == "{");
    if brace_on_line {
        words.pop();
    }
    if words.is_empty() {
        return Err(BvhError::Syntax {
            file,
            line: kw_line,
            detail: format!("{keyword} without a name"),
        });
    }
    if words.iter().any(|w| w == "{" || w == "}") {
        return Err(BvhError::UnbalancedBraces {
            file,
            line: kw_line,
            detail: format!("brace inside the name of {keyword} '{}'", words.join(" ")),
        });
    }
    let name = words.join(" ");
    if !brace_on_line {
        expect_open(lx, &format!("{keyword} {name}"))?;
    }
    Ok(name)
}

fn expect_open<R: BufRead>(lx: &mut Lexer<R>, what: &str) -> Result<()> {
    let file = lx.file();
    match lx.next()? {
        Some(t) if t.text == "{" => Ok(()),
        Some(t) => Err(BvhError::UnbalancedBraces {
            file,
            line: t.line,
            detail: format!("expected '{{' after {what}, found '{}'", t.text),
        }),
        None => Err(BvhError::Truncated {
            file,
            line: lx.line(),
            what: format!("hierarchy ends after {what} (expected '{{')"),
        }),
    }
}

/// Reads the three numbers of an `OFFSET`.
fn read_offset<R: BufRead>(lx: &mut Lexer<R>, owner: &str) -> Result<Vec3> {
    let file = lx.file();
    let mut v = [0.0f32; 3];
    for (k, slot) in v.iter_mut().enumerate() {
        let ctx = || format!("OFFSET of {owner} (component {} of 3)", k + 1);
        match lx.next()? {
            Some(t) => *slot = parse_value(t.text.as_bytes(), &file, t.line, &ctx)?,
            None => {
                return Err(BvhError::Truncated {
                    file,
                    line: lx.line(),
                    what: format!("hierarchy ends inside the {}", ctx()),
                });
            }
        }
    }
    Ok(Vec3::from_array(v))
}

/// Reads `<count> <names...>` after `CHANNELS`.
fn read_channels<R: BufRead>(
    lx: &mut Lexer<R>,
    owner: &str,
    kw_line: usize,
) -> Result<Vec<Channel>> {
    let file = lx.file();
    let count_tok = match lx.next()? {
        Some(t) => t,
        None => {
            return Err(BvhError::Truncated {
                file,
                line: lx.line(),
                what: format!("hierarchy ends after CHANNELS of {owner}"),
            });
        }
    };
    let n: usize = match count_tok.text.parse::<usize>() {
        Ok(n) if n <= 6 => n,
        _ => {
            return Err(BvhError::BadChannelCount {
                file,
                line: count_tok.line,
                detail: format!(
                    "CHANNELS of {owner} must be followed by a count from 0 to 6, found '{}'",
                    count_tok.text
                ),
            });
        }
    };
    let mut channels = Vec::with_capacity(n);
    for i in 0..n {
        let t = match lx.next()? {
            Some(t) => t,
            None => {
                return Err(BvhError::Truncated {
                    file,
                    line: lx.line(),
                    what: format!("hierarchy ends inside CHANNELS of {owner}"),
                });
            }
        };
        match Channel::from_name(&t.text) {
            Some(c) if channels.contains(&c) => {
                return Err(BvhError::Syntax {
                    file,
                    line: t.line,
                    detail: format!("channel {} listed twice for {owner}", c.name()),
                });
            }
            Some(c) => channels.push(c),
            None if is_keyword(&t.text) || t.text.parse::<f64>().is_ok() => {
                return Err(BvhError::BadChannelCount {
                    file,
                    line: kw_line,
                    detail: format!(
                        "CHANNELS of {owner} declares {n} channels but lists {i} (next token '{}' on line {})",
                        t.text, t.line
                    ),
                });
            }
            None => {
                return Err(BvhError::UnknownChannel {
                    file,
                    line: t.line,
                    name: t.text,
                });
            }
        }
    }
    if let Some(extra) = lx.peek_same_line() {
        if let Some(c) = std::str::from_utf8(extra).ok().and_then(Channel::from_name) {
            return Err(BvhError::BadChannelCount {
                file,
                line: kw_line,
                detail: format!(
                    "CHANNELS of {owner} declares {n} channels but lists more ('{}' follows)",
                    c.name()
                ),
            });
        }
    }
    Ok(channels)
}

fn push_joint(
    joints: &mut Vec<Joint>,
    limits: &BvhLimits,
    file: &str,
    name: String,
    parent: Option<usize>,
    line: usize,
) -> Result<usize> {
    if joints.len() >= limits.max_joints {
        return Err(BvhError::TooLarge {
            file: file.to_owned(),
            line,
            what: "joint count",
            value: joints.len() as u64 + 1,
            limit: limits.max_joints as u64,
        });
    }
    joints.push(Joint {
        name,
        parent,
        offset: Vec3::ZERO,
        channels: Vec::new(),
        first_channel: 0,
        end_site: None,
    });
    Ok(joints.len() - 1)
}

/// Parses one `ROOT` subtree (the `ROOT` keyword is already consumed) with an explicit stack.
fn parse_joint_tree<R: BufRead>(
    lx: &mut Lexer<R>,
    limits: &BvhLimits,
    joints: &mut Vec<Joint>,
    root_line: usize,
) -> Result<()> {
    struct Open {
        joint: usize,
        has_offset: bool,
        has_channels: bool,
        line: usize,
    }
    let file = lx.file();
    let mut n_channels: usize = joints.iter().map(|j| j.channels.len()).sum();
    let name = joint_header(lx, "ROOT", root_line)?;
    let root = push_joint(joints, limits, &file, name, None, root_line)?;
    let mut stack = vec![Open {
        joint: root,
        has_offset: false,
        has_channels: false,
        line: root_line,
    }];
    while let Some(top) = stack.last_mut() {
        let owner = joints[top.joint].name.clone();
        let Some(t) = lx.next()? else {
            return Err(BvhError::Truncated {
                file,
                line: lx.line(),
                what: format!(
                    "hierarchy ends inside joint '{owner}' ({} unclosed '{{')",
                    stack.len()
                ),
            });
        };
        match t.text.as_str() {
            "OFFSET" => {
                if top.has_offset {
                    return Err(BvhError::Syntax {
                        file,
                        line: t.line,
                        detail: format!("second OFFSET for joint '{owner}'"),
                    });
                }
                top.has_offset = true;
                joints[top.joint].offset = read_offset(lx, &format!("joint '{owner}'"))?;
            }
            "CHANNELS" => {
                if top.has_channels {
                    return Err(BvhError::Syntax {
                        file,
                        line: t.line,
                        detail: format!("second CHANNELS for joint '{owner}'"),
                    });
                }
                top.has_channels = true;
                let ch = read_channels(lx, &format!("joint '{owner}'"), t.line)?;
                let j = &mut joints[top.joint];
                j.first_channel = n_channels;
                n_channels += ch.len();
                j.channels = ch;
            }
            "JOINT" => {
                if !top.has_offset {
                    return Err(BvhError::Syntax {
                        file,
                        line: t.line,
                        detail: format!("joint '{owner}' has no OFFSET before its children"),
                    });
                }
                let parent = top.joint;
                let name = joint_header(lx, "JOINT", t.line)?;
                let j = push_joint(joints, limits, &file, name, Some(parent), t.line)?;
                joints[j].first_channel = n_channels;
                stack.push(Open {
                    joint: j,
                    has_offset: false,
                    has_channels: false,
                    line: t.line,
                });
            }
            "End" => {
                let site = lx.next()?;
                if site.as_ref().map(|s| s.text.as_str()) != Some("Site") {
                    return Err(BvhError::Syntax {
                        file,
                        line: t.line,
                        detail: format!("expected 'End Site' in joint '{owner}'"),
                    });
                }
                if joints[top.joint].end_site.is_some() {
                    return Err(BvhError::Syntax {
                        file,
                        line: t.line,
                        detail: format!("second End Site for joint '{owner}'"),
                    });
                }
                expect_open(lx, &format!("End Site of '{owner}'"))?;
                match lx.next()? {
                    Some(o) if o.text == "OFFSET" => {}
                    Some(o) => {
                        return Err(BvhError::Syntax {
                            file,
                            line: o.line,
                            detail: format!(
                                "expected OFFSET in End Site of '{owner}', found '{}'",
                                o.text
                            ),
                        });
                    }
                    None => {
                        return Err(BvhError::Truncated {
                            file,
                            line: lx.line(),
                            what: format!("hierarchy ends inside End Site of '{owner}'"),
                        });
                    }
                }
                let off = read_offset(lx, &format!("End Site of '{owner}'"))?;
                match lx.next()? {
                    Some(c) if c.text == "}" => {}
                    Some(c) => {
                        return Err(BvhError::UnbalancedBraces {
                            file,
                            line: c.line,
                            detail: format!(
                                "expected '}}' closing End Site of '{owner}', found '{}'",
                                c.text
                            ),
                        });
                    }
                    None => {
                        return Err(BvhError::Truncated {
                            file,
                            line: lx.line(),
                            what: format!("hierarchy ends inside End Site of '{owner}'"),
                        });
                    }
                }
                joints[top.joint].end_site = Some(off);
            }
            "}" => {
                if !top.has_offset {
                    return Err(BvhError::Syntax {
                        file,
                        line: t.line,
                        detail: format!("joint '{owner}' (line {}) has no OFFSET", top.line),
                    });
                }
                stack.pop();
            }
            "{" => {
                return Err(BvhError::UnbalancedBraces {
                    file,
                    line: t.line,
                    detail: format!("unexpected '{{' inside joint '{owner}'"),
                });
            }
            "MOTION" => {
                return Err(BvhError::UnbalancedBraces {
                    file,
                    line: t.line,
                    detail: format!(
                        "MOTION while joint '{owner}' is open ({} unclosed '{{')",
                        stack.len()
                    ),
                });
            }
            other => {
                return Err(BvhError::Syntax {
                    file,
                    line: t.line,
                    detail: format!(
                        "unexpected '{other}' in joint '{owner}' (expected OFFSET, CHANNELS, JOINT, End Site or '}}')"
                    ),
                });
            }
        }
    }
    Ok(())
}

fn expect_word<R: BufRead>(lx: &mut Lexer<R>, file: &str, word: &str) -> Result<usize> {
    match lx.next()? {
        Some(t) if t.text == word => Ok(t.line),
        Some(t) => Err(BvhError::Syntax {
            file: file.to_owned(),
            line: t.line,
            detail: format!("expected '{word}' in the MOTION header, found '{}'", t.text),
        }),
        None => Err(BvhError::Truncated {
            file: file.to_owned(),
            line: lx.line(),
            what: format!("file ends in the MOTION header (expected '{word}')"),
        }),
    }
}

/// Parses `Frames: N` and `Frame Time: t` (after `MOTION`).
fn parse_motion_header<R: BufRead>(
    lx: &mut Lexer<R>,
    limits: &BvhLimits,
    n_channels: usize,
) -> Result<(usize, f32)> {
    let file = lx.file();
    let frames_line = expect_word(lx, &file, "Frames:")?;
    let count = match lx.next()? {
        Some(t) => t,
        None => {
            return Err(BvhError::Truncated {
                file,
                line: lx.line(),
                what: "file ends after 'Frames:'".into(),
            });
        }
    };
    let n_frames: u64 = match count.text.parse::<u64>() {
        Ok(n) => n,
        Err(e) if *e.kind() == std::num::IntErrorKind::PosOverflow => u64::MAX,
        Err(_) => {
            return Err(BvhError::BadFrameCount {
                file,
                line: count.line,
                token: count.text,
            });
        }
    };
    if n_frames > limits.max_frames as u64 {
        return Err(BvhError::TooLarge {
            file,
            line: count.line,
            what: "frame count",
            value: n_frames,
            limit: limits.max_frames as u64,
        });
    }
    let n_frames = n_frames as usize;
    let values = (n_frames as u64).saturating_mul(n_channels as u64);
    if values > limits.max_values as u64 {
        return Err(BvhError::TooLarge {
            file,
            line: count.line,
            what: "value count (frames x channels)",
            value: values,
            limit: limits.max_values as u64,
        });
    }
    if n_frames > 0 && n_channels == 0 {
        return Err(BvhError::Syntax {
            file,
            line: frames_line,
            detail: format!("{n_frames} frames declared but the hierarchy has no channels"),
        });
    }
    expect_word(lx, &file, "Frame")?;
    expect_word(lx, &file, "Time:")?;
    let t = match lx.next()? {
        Some(t) => t,
        None => {
            return Err(BvhError::Truncated {
                file,
                line: lx.line(),
                what: "file ends after 'Frame Time:'".into(),
            });
        }
    };
    let frame_time = parse_value(t.text.as_bytes(), &file, t.line, &|| {
        "Frame Time".to_owned()
    })?;
    if frame_time <= 0.0 {
        return Err(BvhError::BadFrameTime {
            file,
            line: t.line,
            value: t.text,
        });
    }
    if let Some(extra) = lx.peek_same_line() {
        return Err(BvhError::Syntax {
            file,
            line: t.line,
            detail: format!(
                "unexpected '{}' after the frame time (frames start on the next line)",
                String::from_utf8_lossy(extra)
            ),
        });
    }
    Ok((n_frames, frame_time))
}

/// A whole BVH file in memory: the header plus all frames, contiguous.
#[derive(Clone, Debug, PartialEq)]
pub struct Bvh {
    header: BvhHeader,
    data: Vec<f32>,
}

impl Bvh {
    /// Reads a whole BVH from `reader`; `source` names it in errors (e.g. a path or `<memory>`).
    pub fn from_reader<R: BufRead>(reader: R, source: &str) -> Result<Bvh> {
        Self::from_reader_with_limits(reader, source, BvhLimits::default())
    }

    /// As [`Bvh::from_reader`], with explicit size caps.
    pub fn from_reader_with_limits<R: BufRead>(
        reader: R,
        source: &str,
        limits: BvhLimits,
    ) -> Result<Bvh> {
        let mut rd = BvhReader::with_limits(reader, source, limits)?;
        let total = rd.header.n_frames * rd.header.n_channels;
        // Never trust the declared size for allocation beyond a modest head start.
        let mut data = Vec::with_capacity(total.min(1 << 18));
        while let Some(frame) = rd.next_frame()? {
            data.extend_from_slice(frame);
        }
        Ok(Bvh {
            header: rd.header,
            data,
        })
    }

    /// Parses a BVH held in memory (errors name `<memory>`).
    pub fn from_bytes(bytes: &[u8]) -> Result<Bvh> {
        Self::from_reader(bytes, MEMORY_SOURCE)
    }

    /// Opens and reads a BVH file (errors name the path).
    pub fn from_path(path: impl AsRef<Path>) -> Result<Bvh> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let f = File::open(path).map_err(|source| BvhError::Io {
            file: name.clone(),
            line: 0,
            source,
        })?;
        Self::from_reader(BufReader::with_capacity(1 << 16, f), &name)
    }

    /// The hierarchy and motion header.
    pub fn header(&self) -> &BvhHeader {
        &self.header
    }
    /// The file name (or `<memory>`).
    pub fn source(&self) -> &str {
        &self.header.source
    }
    /// The joints in file order (parents before children).
    pub fn joints(&self) -> &[Joint] {
        &self.header.joints
    }
    /// Seconds per frame.
    pub fn frame_time(&self) -> f32 {
        self.header.frame_time
    }
    /// Number of frames.
    pub fn n_frames(&self) -> usize {
        self.header.n_frames
    }
    /// Channels per frame.
    pub fn n_channels(&self) -> usize {
        self.header.n_channels
    }
    /// All channel values, frame-major (`n_frames x n_channels`).
    pub fn data(&self) -> &[f32] {
        &self.data
    }
    /// The values of one frame, or `None` past the end.
    pub fn frame(&self, i: usize) -> Option<&[f32]> {
        let n = self.header.n_channels;
        self.data
            .get(i.checked_mul(n)?..i.checked_add(1)?.checked_mul(n)?)
    }
    /// Index of the joint with this name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.header.joint_index(name)
    }

    /// True if `frame` is the T-pose frame that the cgspeed BVH conversion of CMU adds at
    /// the start of every file: 96 channels, every rotation channel (3..96) exactly 0 except
    /// LeftUpLeg Z -21, RightUpLeg Z 21, Neck X -16, Neck1 X 21, Head X 11, LeftArm Z -8,
    /// RightArm Z 8 (identical in all 65 cgspeed files of ../shared/data).
    pub fn is_cgspeed_tpose(&self, frame: usize) -> bool {
        const NONZERO: [(usize, f32); 7] = [
            (9, -21.0),
            (24, 21.0),
            (47, -16.0),
            (50, 21.0),
            (53, 11.0),
            (57, -8.0),
            (78, 8.0),
        ];
        if self.header.n_channels != 96 || self.header.joints.len() != 31 {
            return false;
        }
        let Some(v) = self.frame(frame) else {
            return false;
        };
        v.iter().enumerate().skip(3).all(|(i, &x)| {
            let want = NONZERO
                .iter()
                .find(|(k, _)| *k == i)
                .map_or(0.0, |&(_, w)| w);
            x == want
        })
    }

    /// Frames to skip at the start: 1 for a cgspeed file (added T-pose frame 0), else 0.
    pub fn leading_tpose_frames(&self) -> usize {
        usize::from(self.is_cgspeed_tpose(0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Leg
  {
    OFFSET 0 -2 0.5
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 -1 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
1 2 3 10 20 30 0 0 0
4 5 6 -10 -20 -30 1.5e1 .5 -0
";

    #[test]
    fn parses_tiny_hierarchy_and_frames() {
        let b = Bvh::from_bytes(TINY.as_bytes()).expect("tiny parses");
        assert_eq!(b.joints().len(), 2);
        assert_eq!(b.joints()[0].name, "Hips");
        assert_eq!(b.joints()[0].parent, None);
        assert_eq!(b.joints()[1].parent, Some(0));
        assert_eq!(b.joints()[1].offset, Vec3::new(0.0, -2.0, 0.5));
        assert_eq!(b.joints()[1].end_site, Some(Vec3::new(0.0, -1.0, 0.0)));
        assert_eq!(b.joints()[1].first_channel, 6);
        assert_eq!(
            b.joints()[0].channels,
            vec![
                Channel::Xposition,
                Channel::Yposition,
                Channel::Zposition,
                Channel::Zrotation,
                Channel::Xrotation,
                Channel::Yrotation
            ]
        );
        assert_eq!(b.n_channels(), 9);
        assert_eq!(b.n_frames(), 2);
        assert_eq!(b.frame_time(), 0.5);
        assert_eq!(b.data().len(), 18);
        assert_eq!(
            b.frame(1).map(|f| f[6..].to_vec()),
            Some(vec![15.0, 0.5, -0.0])
        );
        assert_eq!(b.frame(2), None);
        assert_eq!(b.source(), "<memory>");
    }

    #[test]
    fn crlf_bom_blank_lines_and_brace_on_name_line_are_accepted() {
        let s = format!(
            "\u{feff}{}",
            TINY.replace("ROOT Hips\n{", "ROOT Hips {")
                .replace('\n', "\r\n")
                .replace("MOTION", "\r\nMOTION")
        ) + "\r\n\r\n";
        let b = Bvh::from_bytes(s.as_bytes()).expect("variant layout parses");
        let a = Bvh::from_bytes(TINY.as_bytes()).expect("tiny parses");
        assert_eq!(a.data(), b.data());
        assert_eq!(a.joints(), b.joints());
    }

    #[test]
    fn streaming_reader_yields_frames_then_none() {
        let mut r = BvhReader::new(TINY.as_bytes(), "x.bvh").expect("header parses");
        assert_eq!(r.header().n_frames(), 2);
        assert_eq!(r.next_frame().expect("f0").map(|f| f[0]), Some(1.0));
        assert_eq!(r.next_frame().expect("f1").map(|f| f[0]), Some(4.0));
        assert!(r.next_frame().expect("end").is_none());
        assert!(r.next_frame().expect("end again").is_none());
    }

    #[test]
    fn line_length_cap_stops_newline_free_input() {
        let lim = BvhLimits {
            max_line_bytes: 64,
            ..BvhLimits::default()
        };
        let s = vec![b'A'; 10_000];
        let e = Bvh::from_reader_with_limits(&s[..], "long.bvh", lim).expect_err("too long");
        assert!(matches!(e, BvhError::TooLarge { line: 1, .. }), "{e}");
    }
}
