//! Cost of the verification norms on the 5-state PI+FF closed loop (C.14) with the thesis's
//! K = [2428.6 20.2 2.8e4], ZOH model at 1 ms, G = 1, from w = [r, v1, v2] to the tracking
//! error e_k = r_k - y_k - v2_k. Off-line analysis, not real-time code.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use eha_control::EhaParams;
use eha_control::analysis::{
    DiscreteSystem, h2_norm, hinf_norm_hamiltonian, hinf_norm_sweep, pi_ff_error_closed_loop,
};
use eha_control::model::design::{appendix_c_zoh, pi_ff_augmented};

fn thesis_loop() -> DiscreteSystem {
    let model = appendix_c_zoh(&EhaParams::THESIS, 1e-3).expect("thesis parameters are valid");
    let aug = pi_ff_augmented(&model, 1.0);
    pi_ff_error_closed_loop(&aug, [2428.6, 20.2, 2.8e4], 1e-3).expect("shapes are consistent")
}

fn norms(c: &mut Criterion) {
    let sys = thesis_loop();
    c.bench_function("hinf_sweep_pi_ff_5_states", |b| {
        b.iter(|| hinf_norm_sweep(black_box(&sys)).expect("stable"))
    });
    c.bench_function("hinf_hamiltonian_pi_ff_5_states", |b| {
        b.iter(|| hinf_norm_hamiltonian(black_box(&sys)).expect("stable"))
    });
    c.bench_function("h2_pi_ff_5_states", |b| {
        b.iter(|| h2_norm(black_box(&sys)).expect("stable"))
    });
}

criterion_group!(benches, norms);
criterion_main!(benches);
