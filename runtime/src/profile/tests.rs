use super::*;

fn rel_err(got: u64, want: f64) -> f64 {
    (got as f64 - want).abs() / want
}

#[test]
fn every_value_falls_inside_its_bucket_and_buckets_are_narrow() {
    let mut values: Vec<u64> = (0..5000).collect();
    values.extend((0..64).map(|k| 1u64 << k));
    values.extend((1..64).map(|k| (1u64 << k) - 1));
    values.extend([u64::MAX, 123_456_789, 987_654_321_012]);
    for v in values {
        let i = bucket_index(v);
        assert!(i < NUM_BUCKETS);
        let (lo, hi) = bucket_bounds(i);
        assert!(lo <= v && v <= hi, "{v} not in bucket {i} = [{lo}, {hi}]");
        // Width at most 1/16 of the lower bound: log-spaced, 16 per octave.
        assert!(
            (hi - lo) as f64 <= lo as f64 / 16.0,
            "bucket [{lo}, {hi}] too wide"
        );
    }
    // Monotone: larger values never land in lower buckets.
    let mut last = 0;
    for v in (0..100_000u64).step_by(7) {
        let i = bucket_index(v);
        assert!(i >= last);
        last = i;
    }
}

#[test]
fn percentiles_of_a_uniform_distribution() {
    let h = Histogram::new();
    for v in 1..=100_000u64 {
        h.record(v);
    }
    assert_eq!(h.count(), 100_000);
    assert_eq!((h.min(), h.max()), (Some(1), Some(100_000)));
    assert!((h.mean().expect("values") - 50_000.5).abs() < 1e-6);
    for (q, want) in [
        (0.5, 50_000.0),
        (0.95, 95_000.0),
        (0.99, 99_000.0),
        (0.01, 1000.0),
    ] {
        let got = h.percentile(q).expect("values");
        assert!(
            rel_err(got, want) < 1.0 / 32.0 + 1e-3,
            "q {q}: {got} vs {want}"
        );
    }
    assert_eq!(h.percentile(1.0), Some(100_000));
    assert_eq!(h.percentile(0.0), Some(1));
}

#[test]
fn percentiles_of_an_exponential_distribution() {
    // Exact quantiles of Exp(mean 20 us), evaluated at (i + 0.5) / n.
    let (n, mean) = (200_000u64, 20_000.0f64);
    let h = Histogram::new();
    for i in 0..n {
        let u = (i as f64 + 0.5) / n as f64;
        h.record((-mean * (1.0 - u).ln()) as u64);
    }
    for q in [0.5f64, 0.95, 0.99] {
        let want = -mean * (1.0 - q).ln();
        let got = h.percentile(q).expect("values");
        assert!(rel_err(got, want) < 0.035, "q {q}: {got} vs {want}");
    }
}

#[test]
fn constant_and_empty_histograms() {
    let h = Histogram::new();
    assert_eq!(h.percentile(0.5), None);
    assert_eq!(h.mean(), None);
    for _ in 0..10 {
        h.record(777_777);
    }
    // Clamped to the exact min/max, so a constant comes back exactly.
    assert_eq!(h.percentile(0.5), Some(777_777));
    assert_eq!(h.percentile(0.99), Some(777_777));
    h.record(0);
    assert_eq!(h.min(), Some(0));
    h.reset();
    assert_eq!((h.count(), h.max()), (0, None));
}

#[test]
fn concurrent_recording_loses_nothing() {
    let p = Profiler::new(64);
    std::thread::scope(|s| {
        for t in 0..4u64 {
            let p = &p;
            s.spawn(move || {
                for i in 0..10_000 {
                    p.record_span(Stage::Fk, i, 100 + t);
                }
            });
        }
    });
    let h = p.histogram(Stage::Fk);
    assert_eq!(h.count(), 40_000);
    assert_eq!((h.min(), h.max()), (Some(100), Some(103)));
    let spans = p.recent_spans();
    assert!(spans.len() <= 64 && !spans.is_empty());
    assert!(
        spans
            .iter()
            .all(|s| s.stage == Stage::Fk && (100..104).contains(&s.dur_ns))
    );
}

#[test]
fn ring_keeps_only_the_last_k_spans_in_order() {
    let p = Profiler::new(8);
    for i in 0..20u64 {
        p.record_span(Stage::Blend, 1000 * i, i);
    }
    let spans = p.recent_spans();
    let durs: Vec<u64> = spans.iter().map(|s| s.dur_ns).collect();
    assert_eq!(durs, (12..20).collect::<Vec<_>>());
    // Plain records (no span) do not enter the ring.
    p.record(Stage::QueueDepth, 3);
    assert_eq!(p.recent_spans().len(), 8);
    assert_eq!(p.histogram(Stage::QueueDepth).count(), 1);
}

#[test]
fn chrome_trace_is_valid_json_with_complete_events_in_microseconds() {
    let p = Profiler::new(16);
    p.record_span(Stage::DenoiseStep, 1_234_567, 2_500);
    p.record_span(Stage::PoseSample, 5, 999);
    let v = p.time(Stage::Vjp, || 41 + 1);
    assert_eq!(v, 42);
    drop(p.span(Stage::Rewards));
    let mut buf = Vec::new();
    p.write_chrome_trace(&mut buf).expect("write to a Vec");
    let json: serde_json::Value = serde_json::from_slice(&buf).expect("trace parses");
    let events = json["traceEvents"].as_array().expect("traceEvents array");
    assert_eq!(events.len(), 4);
    for e in events {
        assert_eq!(e["ph"], "X");
        assert!(e["ts"].as_f64().is_some() && e["dur"].as_f64().is_some());
        assert!(e["tid"].as_u64().is_some_and(|t| t >= 1));
        assert!(e["pid"].as_u64().is_some());
    }
    // Sorted by start; ns are kept as three decimals of us.
    assert_eq!(events[0]["name"], "pose_sample");
    assert_eq!(events[0]["ts"].as_f64(), Some(0.005));
    assert_eq!(events[0]["dur"].as_f64(), Some(0.999));
    let denoise = events
        .iter()
        .find(|e| e["name"] == "denoise_step")
        .expect("denoise");
    assert_eq!(denoise["ts"].as_f64(), Some(1234.567));
    assert_eq!(denoise["dur"].as_f64(), Some(2.5));
    assert!(events.iter().any(|e| e["name"] == "vjp"));
    assert!(events.iter().any(|e| e["name"] == "rewards"));
}

#[test]
fn empty_trace_is_valid_json() {
    let p = Profiler::new(4);
    let mut buf = Vec::new();
    p.write_chrome_trace(&mut buf).expect("write");
    let json: serde_json::Value = serde_json::from_slice(&buf).expect("parses");
    assert_eq!(json["traceEvents"].as_array().map(Vec::len), Some(0));
}

#[test]
fn table_lists_stages_with_values_and_their_units() {
    let p = Profiler::new(4);
    for v in [1_000u64, 2_000, 3_000_000] {
        p.record(Stage::Fk, v);
    }
    p.record(Stage::QueueDepth, 2);
    let table = p.report().to_string();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 3, "{table}");
    assert!(lines[0].starts_with("stage") && lines[0].contains("p99"));
    assert!(
        lines[1].starts_with("fk") && lines[1].contains("3.00 ms"),
        "{table}"
    );
    assert!(lines[1].contains("1.00 ms"), "mean: {table}");
    assert!(
        lines[1].contains("2.02 us"),
        "p50 = midpoint of bucket [1984, 2047]: {table}"
    );
    assert!(
        lines[2].starts_with("queue_depth") && lines[2].contains("2.0"),
        "{table}"
    );
    assert!(!table.contains("denoise_step"));
}
