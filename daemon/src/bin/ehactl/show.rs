//! Human-readable views of the daemon's answers. They read the JSON loosely (a missing or
//! null number shows as "-") so that a newer daemon's extra fields never break the display.

use serde_json::Value;

fn num(v: &Value, key: &str) -> Option<f64> {
    v.get(key).and_then(Value::as_f64)
}

fn int(v: &Value, key: &str) -> u64 {
    v.get(key).and_then(Value::as_u64).unwrap_or(0)
}

fn text<'a>(v: &'a Value, key: &str) -> &'a str {
    v.get(key).and_then(Value::as_str).unwrap_or("-")
}

/// A length in mm, or "-" when unknown.
fn mm(x: Option<f64>) -> String {
    x.map_or("-".into(), |x| format!("{:.4} mm", x * 1e3))
}

fn trip(v: &Value) -> Option<String> {
    let t = v.as_object()?;
    let reason = t.get("reason").and_then(Value::as_str).unwrap_or("-");
    Some(format!(
        "{reason} at tick {} (0 V from tick {}): {}",
        t.get("tick").and_then(Value::as_u64).unwrap_or(0),
        t.get("safe_at_tick").and_then(Value::as_u64).unwrap_or(0),
        t.get("detail").and_then(Value::as_str).unwrap_or("")
    ))
}

/// `ehactl trips`: one line per trip, oldest first.
pub fn trips(list: &Value) -> String {
    let lines: Vec<String> = list
        .as_array()
        .map(|a| a.iter().filter_map(trip).collect())
        .unwrap_or_default();
    if lines.is_empty() {
        "no trips".into()
    } else {
        lines.join("\n")
    }
}

pub fn status(s: &Value) -> String {
    let mut out = Vec::new();
    let estop = if s["estop_latched"].as_bool() == Some(true) {
        "  (e-stop latched)"
    } else {
        ""
    };
    out.push(format!("state       {}{estop}", text(s, "lifecycle")));
    out.push(format!(
        "loop        tick {}  t = {:.3} s  heartbeat {}",
        int(s, "tick"),
        num(s, "t").unwrap_or(f64::NAN),
        int(s, "heartbeat")
    ));
    let (x, r) = (num(s, "position"), num(s, "reference"));
    let e = x.zip(r).map(|(x, r)| r - x);
    out.push(format!(
        "position    {}  reference {}  error {}",
        mm(x),
        mm(r),
        mm(e)
    ));
    out.push(format!(
        "command     {}",
        num(s, "command_volts").map_or("-".into(), |u| format!("{u:.3} V"))
    ));
    out.push(format!("controller  {}", text(s, "controller")));
    out.push(format!("reference   {}", text(s, "reference_kind")));
    let sch = &s["scheduling"];
    let cpu = sch["cpu"]
        .as_u64()
        .map_or("no CPU pinning".to_string(), |c| format!("CPU {c}"));
    let locked = if sch["memory_locked"].as_bool() == Some(true) {
        "memory locked"
    } else {
        "memory not locked"
    };
    out.push(format!(
        "scheduling  {}, {cpu}, {locked}",
        text(sch, "policy")
    ));
    out.push(match s.get("recording").filter(|r| !r.is_null()) {
        Some(r) if r["error"].is_string() => format!(
            "recording   STOPPED BY A WRITE ERROR: {} ({} records in {}, {} lost; \
             `ehactl record stop` to acknowledge)",
            text(r, "error"),
            int(r, "records"),
            text(r, "path"),
            int(r, "lost")
        ),
        Some(r) => format!(
            "recording   {} ({} records, {} dropped)",
            text(r, "path"),
            int(r, "records"),
            int(r, "dropped")
        ),
        None => "recording   off".into(),
    });
    if let Some(t) = trip(&s["trip"]) {
        out.push(format!("trip        {t}"));
    } else if let Some(t) = trip(&s["last_trip"]) {
        out.push(format!("last trip   {t}"));
    }
    out.join("\n")
}

pub const WATCH_HEADER: &str =
    "        t [s]  state     reference [mm]  position [mm]  error [mm]  command [V]  controller";

pub fn watch_line(s: &Value) -> String {
    let f = |x: Option<f64>, scale: f64| x.map_or("-".to_string(), |x| format!("{:.4}", x * scale));
    let (x, r) = (num(s, "position"), num(s, "reference"));
    format!(
        "{:>13}  {:<8}  {:>14}  {:>13}  {:>10}  {:>11}  {}",
        num(s, "t").map_or("-".into(), |t| format!("{t:.3}")),
        text(s, "lifecycle"),
        f(r, 1e3),
        f(x, 1e3),
        f(x.zip(r).map(|(x, r)| r - x), 1e3),
        num(s, "command_volts").map_or("-".into(), |u| format!("{u:.3}")),
        text(s, "controller")
    )
}

pub fn stats(s: &Value) -> String {
    let mut out = Vec::new();
    out.push(format!(
        "ticks {}  overruns {}  missed periods {}  max overrun {:.1} us",
        int(s, "ticks"),
        int(s, "overruns"),
        int(s, "missed_periods"),
        int(s, "max_overrun_ns") as f64 / 1e3
    ));
    out.push(format!(
        "stale samples {}  dropped records {}  trips {}  switches {}",
        int(s, "stale_samples"),
        int(s, "dropped_records"),
        int(s, "trips"),
        int(s, "switches")
    ));
    let c: Vec<String> = s["compute_ns"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|v| {
                    v.as_f64()
                        .map_or("-".into(), |ns| format!("{:.1} us", ns / 1e3))
                })
                .collect()
        })
        .unwrap_or_default();
    if c.len() == 3 {
        out.push(format!(
            "compute per tick  p50 {}  p99 {}  max {}",
            c[0], c[1], c[2]
        ));
    }
    let bounds: Vec<f64> = s["lateness_bounds_us"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default();
    let counts: Vec<u64> = s["lateness_counts"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_u64).collect())
        .unwrap_or_default();
    if !counts.is_empty() {
        out.push("wake-up lateness:".into());
        // The service's buckets are fine (1 us at the bottom); shown on coarse edges.
        const SHOWN: [f64; 10] = [
            5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0,
        ];
        let mut coarse = [0u64; SHOWN.len() + 1];
        for (i, n) in counts.iter().enumerate() {
            // Bucket i holds (bounds[i-1], bounds[i]]; the last holds everything above.
            let upper = bounds.get(i).copied().unwrap_or(f64::INFINITY);
            coarse[SHOWN.partition_point(|&e| e < upper)] += n;
        }
        let most = coarse.iter().copied().max().unwrap_or(0).max(1);
        for (i, n) in coarse.iter().enumerate() {
            let label = match SHOWN.get(i) {
                Some(hi) => format!("<= {hi} us"),
                None => format!(" > {} us", SHOWN[SHOWN.len() - 1]),
            };
            let bar = "#".repeat(((*n as f64 / most as f64) * 40.0).ceil() as usize);
            out.push(
                format!("  {label:>12}  {n:>10}  {bar}")
                    .trim_end()
                    .to_string(),
            );
        }
        if let Some(m) = s["lateness_max_us"].as_f64() {
            out.push(format!("  max {m:.1} us"));
        }
    }
    out.join("\n")
}

pub fn controllers(list: &Value) -> String {
    let Some(items) = list.as_array() else {
        return list.to_string();
    };
    let mut out = vec![format!("{:<2}{:<14}{:<8}gains", "", "name", "ready")];
    for c in items {
        out.push(format!(
            "{:<2}{:<14}{:<8}{}",
            if c["active"].as_bool() == Some(true) {
                "*"
            } else {
                ""
            },
            text(c, "name"),
            if c["ready"].as_bool() == Some(true) {
                "yes"
            } else {
                "no"
            },
            text(c, "gains")
        ));
    }
    out.join("\n")
}

pub fn recording_summary(r: &Value) -> String {
    let mut out = format!(
        "recorded {} records (ticks {}..{}), {} dropped, to {}",
        int(r, "records"),
        int(r, "first_tick"),
        int(r, "last_tick"),
        int(r, "dropped"),
        text(r, "path")
    );
    if let Some(m) = r["mcap"].as_str() {
        out.push_str(&format!(" and {m}"));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_shows_the_scheduling_the_loop_got_and_survives_nulls() {
        let s = serde_json::json!({
            "lifecycle": "armed", "estop_latched": false, "tick": 5, "t": 0.005,
            "heartbeat": 5, "position": null, "reference": 0.01, "command_volts": 1.0,
            "controller": "pid", "reference_kind": "D.4 x0.2",
            "scheduling": {"policy": "SCHED_OTHER (SCHED_FIFO refused: EPERM)", "cpu": null, "memory_locked": false},
            "recording": null, "trip": null, "last_trip": null
        });
        let text = status(&s);
        assert!(text.contains("SCHED_FIFO refused: EPERM"), "{text}");
        assert!(text.contains("position    -"), "{text}");
        assert!(text.contains("recording   off"), "{text}");
    }

    #[test]
    fn the_histogram_labels_the_overflow_bucket() {
        let s = serde_json::json!({
            "lateness_bounds_us": [10.0, 100.0], "lateness_counts": [3, 2, 1],
            "compute_ns": [1000.0, 2000.0, 5000.0]
        });
        let text = stats(&s);
        // Fine buckets are summed onto the shown edges; the overflow bucket is "> 5000 us".
        let count = |label: &str| -> u64 {
            let line = text.lines().find(|l| l.contains(label)).unwrap();
            line.split_whitespace().nth(3).unwrap().parse().unwrap()
        };
        assert_eq!(count("<= 10 us"), 3, "{text}");
        assert_eq!(count("<= 100 us"), 2, "{text}");
        assert_eq!(count("> 5000 us"), 1, "{text}");
        assert!(text.contains("p99 2.0 us"), "{text}");
    }
}
