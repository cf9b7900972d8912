use super::*;
use crate::fault::FaultSpec;
use eha_control::EhaParams;

fn rig(cfg: SimRigConfig) -> SimRig {
    SimRig::new(cfg).unwrap()
}

fn run(rig: &mut SimRig, volts: f64, periods: usize) -> Vec<Output> {
    (0..periods).map(|_| rig.step(volts)).collect()
}

#[test]
fn zero_command_from_rest_stays_at_rest() {
    let mut r = rig(SimRigConfig::default());
    let first = r.reset();
    assert_eq!(first.sample.seq, 0);
    assert_eq!(first.sample.flags, SAMPLE_VALID);
    for out in run(&mut r, 0.0, 2000) {
        assert_eq!(out.sample.counts, 0);
        assert_eq!(out.truth.x, 0.0);
        assert_eq!(out.truth.v, 0.0);
        assert_eq!(out.truth.u_applied, 0.0);
    }
    let p_acc = EhaParams::THESIS.accumulator_pressure;
    assert_eq!(r.last().truth.p1, p_acc);
    assert_eq!(r.last().truth.p2, p_acc);
}

/// Once the pressures have built up the pump flow sets the speed: v = Dp Kv u / Ap (docs/plant.md
/// §2.2: 0.137 m/s at 10 V); leakage and friction take off well under 1 %.
#[test]
fn constant_command_moves_at_the_pump_flow_speed() {
    let p = EhaParams::THESIS;
    for volts in [10.0, 5.0, -5.0] {
        let mut r = rig(SimRigConfig::default());
        r.reset();
        let out = run(&mut r, volts, 300);
        // Speed from encoder samples between 0.1 s and 0.3 s.
        let x = |k: usize| out[k - 1].sample.counts as f64 * 1e-7;
        let speed = (x(300) - x(100)) / 0.2;
        // The DAC's full scale is one LSB short of 10 V.
        let u = Dac::new(16, 10.0).unwrap().output(volts);
        let expected = p.pump_displacement * p.kv() * u / p.piston_area;
        assert!(
            (speed / expected - 1.0).abs() < 0.01,
            "{volts} V: {speed} vs {expected}"
        );
        if volts == 10.0 {
            assert!((speed - 0.137).abs() < 0.002, "{speed}");
        }
        assert_eq!(out[299].sample.seq, 300);
        assert_eq!(out[299].truth.u_applied, u);
    }
}

#[test]
fn samples_are_the_truth_quantised_to_the_resolution() {
    let res = 1e-5;
    let mut cfg = SimRigConfig::default();
    cfg.sensor.resolution = res;
    let mut r = rig(cfg);
    r.reset();
    for (k, out) in run(&mut r, 3.0, 400).iter().enumerate() {
        let s = out.sample;
        assert_eq!(s.seq, k as u64 + 1);
        assert_eq!(s.t_ns, (k as u64 + 1) * 1_000_000);
        assert_eq!(s.counts, (out.truth.x / res).round() as i64);
        assert!((s.counts as f64 * res - out.truth.x).abs() <= 0.5 * res + 1e-15);
    }
}

fn noisy(seed: u64, delay: u32) -> SimRigConfig {
    let mut cfg = SimRigConfig::default();
    cfg.sensor.noise = Noise::Gaussian { sigma: 2e-6 };
    cfg.sensor.seed = seed;
    cfg.sensor.delay_samples = delay;
    cfg.truth.drift.amplitude = 0.1;
    cfg
}

fn samples(cfg: SimRigConfig, periods: usize) -> Vec<SampleMsg> {
    let mut r = rig(cfg);
    let mut v = vec![r.reset().sample];
    // A command that varies, so the plant goes somewhere interesting.
    for k in 0..periods {
        v.push(r.step(4.0 * (k as f64 * 0.01).sin()).sample);
    }
    v
}

#[test]
fn same_seed_same_samples() {
    let a = samples(noisy(42, 0), 1000);
    let b = samples(noisy(42, 0), 1000);
    assert_eq!(a, b);
    let c = samples(noisy(43, 0), 1000);
    assert_ne!(a, c);
}

#[test]
fn reset_starts_the_same_run_again() {
    let mut r = rig(noisy(5, 2));
    let first: Vec<Output> = std::iter::once(r.reset())
        .chain(run(&mut r, 2.0, 300))
        .collect();
    let again: Vec<Output> = std::iter::once(r.reset())
        .chain(run(&mut r, 2.0, 300))
        .collect();
    assert_eq!(first, again);
}

#[test]
fn delay_shifts_samples_by_the_configured_count() {
    let d = 7;
    let plain = samples(noisy(9, 0), 500);
    let late = samples(noisy(9, d), 500);
    for k in 0..plain.len() {
        assert_eq!(late[k].seq, k as u64);
        let expected = plain[k.saturating_sub(d as usize)].counts;
        if k >= d as usize {
            assert_eq!(late[k].counts, expected, "k = {k}");
        } else {
            // Before the delay has filled, the rest reading (the seq-0 one) is repeated.
            assert_eq!(late[k].counts, plain[0].counts, "k = {k}");
        }
    }
}

#[test]
fn injected_faults_show_in_the_samples() {
    let cfg = SimRigConfig {
        faults: vec![
            "nan@10+2".parse::<FaultSpec>().unwrap(),
            "jump=0.001@0.02s".parse().unwrap(),
        ],
        ..Default::default()
    };
    let mut r = rig(cfg);
    r.reset();
    let out = run(&mut r, 0.0, 30);
    for o in &out {
        let k = o.sample.seq;
        let nan = (10..12).contains(&k);
        assert_eq!(o.sample.flags & SAMPLE_VALID == 0, nan, "k = {k}");
        let expected = if nan {
            0
        } else if k >= 20 {
            10_000
        } else {
            0
        };
        assert_eq!(o.sample.counts, expected, "k = {k}");
        // The truth is never faulted.
        assert_eq!(o.truth.x, 0.0);
    }
}

#[test]
fn bad_configurations_are_refused_with_the_field() {
    let cfg = SimRigConfig {
        period: 0.0,
        ..Default::default()
    };
    assert!(matches!(SimRig::new(cfg).unwrap_err(), SimError::Period(_)));
    let cfg = SimRigConfig {
        dac_bits: 40,
        ..Default::default()
    };
    assert!(
        SimRig::new(cfg)
            .unwrap_err()
            .to_string()
            .contains("dac_bits")
    );
    let mut cfg = SimRigConfig::default();
    cfg.sensor.resolution = -1.0;
    assert!(
        SimRig::new(cfg)
            .unwrap_err()
            .to_string()
            .contains("resolution")
    );
    let mut cfg = SimRigConfig::default();
    cfg.truth.substeps = 0;
    assert!(
        SimRig::new(cfg)
            .unwrap_err()
            .to_string()
            .contains("substeps")
    );
}

#[test]
fn the_shipped_config_builds_the_default_rig() {
    let c = eha_config::Config::embedded_default();
    let cfg = SimRigConfig::from_config(&c);
    assert_eq!(cfg.period, 1e-3);
    assert_eq!(cfg.sensor.resolution, 1e-7);
    assert_eq!(cfg.dac_bits, 16);
    assert_eq!(cfg.max_volts, 10.0);
    assert_eq!(cfg.truth, SimRigConfig::default().truth);
    SimRig::new(cfg).unwrap();
}
