//! Speed of the truth plant alone (docs/plant.md §3.4: RK4, 20 sub-steps per 1 ms period).
//!
//! Criterion's throughput is in simulated control periods per second: 1000 elem/s is real
//! time, so "x real time" = thrpt / 1000. With `--bench` a plain timing over 20 simulated
//! seconds is also printed as "simulated seconds per wall second".

use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, Throughput};
use eha_control::model::{FrictionDrift, TruthConfig, TruthPlant};

const TS: f64 = 1e-3;

fn command(t: f64) -> f64 {
    // Large enough to move through the friction minimum, small enough to stay in the stroke.
    4.0 * (std::f64::consts::TAU * 2.0 * t).sin()
}

fn configs() -> [(&'static str, TruthConfig); 2] {
    [
        ("nominal", TruthConfig::default()),
        (
            "drift_and_lag",
            TruthConfig {
                drift: FrictionDrift::thesis_ten_percent(),
                motor_lag: Some(0.005),
                ..TruthConfig::default()
            },
        ),
    ]
}

fn bench_truth(c: &mut Criterion) {
    let mut group = c.benchmark_group("truth");
    for (name, cfg) in configs() {
        group.throughput(Throughput::Elements(1000));
        group.bench_function(format!("{name}/1s_at_1ms"), |b| {
            let mut plant = TruthPlant::new(cfg).expect("valid config");
            b.iter(|| {
                plant.reset();
                black_box(plant.run(TS, 1000, |t, _| command(black_box(t))))
            });
        });
    }
    group.finish();
}

/// Simulated seconds per wall second over a 20 s run, for each configuration.
fn report_real_time_factor() {
    for (name, cfg) in configs() {
        let mut plant = TruthPlant::new(cfg).expect("valid config");
        let steps = 20_000;
        let start = Instant::now();
        let s = plant.run(TS, steps, |t, _| command(black_box(t)));
        let wall = start.elapsed().as_secs_f64();
        black_box(s);
        let simulated = steps as f64 * TS;
        println!(
            "truth/{name}: {simulated} s simulated in {:.1} ms wall = {:.0} simulated s per wall s \
             ({:.2} us per 1 ms period)",
            wall * 1e3,
            simulated / wall,
            wall / steps as f64 * 1e6
        );
    }
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench_truth(&mut c);
    c.final_summary();
    if std::env::args().any(|a| a == "--bench") {
        report_real_time_factor();
    }
}
