//! One control tick = EKF step + controller step, on a realistic input sequence: a 10 mm, 1 Hz
//! cosine reference, the load following it 5 ms late, positions quantised to 0.1 um, 1 % of the
//! samples missing. Criterion reports the median (p50) per tick; a second pass times 200 000
//! single ticks to report the tail (p99, p99.9, max), which criterion does not give. The budget
//! is p99 < 10 us, 1 % of the 1 ms period.

use std::f64::consts::TAU;
use std::hint::black_box;
use std::time::Instant;

use criterion::Criterion;
use eha_control::EhaParams;
use eha_control::controller::{
    ControlInput, Controller, H2Controller, HinfPiFf, HinfPiFfGains, Pid, PidGains, SisoStateSpace,
    SlidingMode, SlidingModeSettings, SlidingUncertainty,
};
use eha_control::estimator::{Ekf, EkfConfig, StateEstimate};
use eha_control::reference::RefSample;

const TS: f64 = 0.001;
const RES: f64 = 1e-7;
const TICKS: usize = 3000;

/// Reference samples and measured positions of one 3 s run.
struct Sequence {
    reference: Vec<RefSample>,
    measured: Vec<f64>,
}

fn cosine(t: f64) -> RefSample {
    let (a, w) = (0.01, TAU);
    let (s, c) = (w * t).sin_cos();
    RefSample {
        r: a * (1.0 - c),
        dr: a * w * s,
        d2r: a * w * w * c,
    }
}

fn sequence() -> Sequence {
    let reference: Vec<RefSample> = (0..=TICKS).map(|k| cosine(k as f64 * TS)).collect();
    let measured = (0..TICKS)
        .map(|k| {
            if k % 100 == 37 {
                f64::NAN
            } else {
                let lagged = cosine(k as f64 * TS - 0.005).r;
                (lagged / RES).round() * RES
            }
        })
        .collect();
    Sequence {
        reference,
        measured,
    }
}

/// EKF + controller, walking round the sequence.
struct Loop<C> {
    ekf: Ekf,
    controller: C,
    seq: Sequence,
    k: usize,
    u_prev: f64,
}

impl<C: Controller> Loop<C> {
    fn new(controller: C) -> Self {
        let ekf = Ekf::new(EhaParams::THESIS, EkfConfig::for_encoder(RES, TS), 0.0).unwrap();
        Self {
            ekf,
            controller,
            seq: sequence(),
            k: 0,
            u_prev: 0.0,
        }
    }

    #[inline]
    fn tick(&mut self) -> f64 {
        let k = self.k;
        let y = self.seq.measured[k];
        let estimate: StateEstimate = self.ekf.step(y, self.u_prev);
        let input = ControlInput {
            t: k as f64 * TS,
            reference: self.seq.reference[k],
            reference_next: self.seq.reference[k + 1],
            measured: y,
            estimate,
            u_prev: self.u_prev,
        };
        let u = self.controller.step(&input);
        self.u_prev = u.clamp(-10.0, 10.0);
        self.k += 1;
        if self.k == TICKS {
            self.k = 0;
            self.ekf.reset(0.0);
            self.controller.reset();
        }
        u
    }
}

fn hinf() -> HinfPiFf {
    HinfPiFf::new(HinfPiFfGains::THESIS).unwrap()
}

fn pid() -> Pid {
    let gains = PidGains {
        kp: 2000.0,
        ki: 2000.0,
        kd: 5.0,
        derivative_filter_hz: 100.0,
    };
    Pid::new(gains, TS, 10.0).unwrap()
}

/// The shipped H2 design (order 4 with a first-order reference model), read from its gains file.
fn h2() -> H2Controller {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/shipped/gains/eha-h2.toml"
    );
    let text = std::fs::read_to_string(path).expect("shipped H2 gains");
    let file: toml::Table = text.parse().expect("gains TOML");
    let block = |name: &str| {
        let t = file["gains"][name].as_table().expect("state-space table");
        let m = |k: &str| -> Vec<Vec<f64>> {
            t[k].as_array()
                .unwrap()
                .iter()
                .map(|row| {
                    row.as_array()
                        .unwrap()
                        .iter()
                        .map(|v| v.as_float().unwrap())
                        .collect()
                })
                .collect()
        };
        SisoStateSpace::from_rows(&m("a"), &m("b"), &m("c"), &m("d")).unwrap()
    };
    H2Controller::new(block("reference_model"), block("feedback")).unwrap()
}

fn rsmc() -> SlidingMode {
    SlidingMode::new(
        "rsmc",
        &EhaParams::THESIS,
        TS,
        SlidingModeSettings::THESIS_RSMC,
    )
    .unwrap()
}

/// The Wang 2008-style law: LQR surface (config/shipped/sim.toml), no uncertainty bounds.
fn wang() -> SlidingMode {
    let settings = SlidingModeSettings {
        surface: [1265.05, 156.316],
        uncertainty: SlidingUncertainty::None,
        ..SlidingModeSettings::THESIS_RSMC
    };
    SlidingMode::new("wang_smc", &EhaParams::THESIS, TS, settings).unwrap()
}

fn bench_ticks(c: &mut Criterion) {
    let mut ekf = Ekf::new(EhaParams::THESIS, EkfConfig::for_encoder(RES, TS), 0.0).unwrap();
    let seq = sequence();
    let mut k = 0;
    c.bench_function("ekf_step", |b| {
        b.iter(|| {
            let e = ekf.step(black_box(seq.measured[k]), black_box(1.0));
            k = (k + 1) % TICKS;
            e
        })
    });
    let mut l = Loop::new(hinf());
    c.bench_function("tick/ekf+hinf_pi_ff", |b| b.iter(|| black_box(l.tick())));
    let mut l = Loop::new(pid());
    c.bench_function("tick/ekf+pid", |b| b.iter(|| black_box(l.tick())));
    let mut l = Loop::new(h2());
    c.bench_function("tick/ekf+h2", |b| b.iter(|| black_box(l.tick())));
    let mut l = Loop::new(rsmc());
    c.bench_function("tick/ekf+rsmc", |b| b.iter(|| black_box(l.tick())));
    let mut l = Loop::new(wang());
    c.bench_function("tick/ekf+wang_smc", |b| b.iter(|| black_box(l.tick())));
}

/// Times single ticks (the timer's own cost, some tens of ns, is included).
fn tail<C: Controller>(name: &str, mut l: Loop<C>) {
    const N: usize = 200_000;
    for _ in 0..TICKS {
        black_box(l.tick());
    }
    let mut ns = Vec::with_capacity(N);
    for _ in 0..N {
        let t0 = Instant::now();
        black_box(l.tick());
        ns.push(t0.elapsed().as_nanos() as u64);
    }
    ns.sort_unstable();
    let at = |q: f64| ns[((N as f64 * q) as usize).min(N - 1)];
    println!(
        "{name}: {N} ticks, p50 {} ns, p99 {} ns, p99.9 {} ns, max {} ns",
        at(0.5),
        at(0.99),
        at(0.999),
        ns[N - 1]
    );
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench_ticks(&mut c);
    c.final_summary();
    // Only when benchmarking for real (`cargo bench`), not under `cargo test --benches`.
    if std::env::args().any(|a| a == "--bench") {
        tail("tail tick/ekf+hinf_pi_ff", Loop::new(hinf()));
        tail("tail tick/ekf+pid", Loop::new(pid()));
        tail("tail tick/ekf+h2", Loop::new(h2()));
        tail("tail tick/ekf+rsmc", Loop::new(rsmc()));
        tail("tail tick/ekf+wang_smc", Loop::new(wang()));
    }
}
