//! The run-time H2 controller in closed loop, against the analysis module's simulation of the
//! generalised plant (B.2) with the controller (B.3), and with H2-optimal controllers built
//! here (the eha-synth LMI design cannot be a dependency of eha-control).
//!
//! The H2 design: the generalised plant made regular with an input-disturbance channel
//! `sigma_u B2`, a measurement-noise channel `sigma_m` and a control weight `rho` in e1; its
//! H2-optimal controller is the LQG controller in current-estimator form, built from two DAREs
//! (`analysis::dare`). Optimality is checked through `analysis::h2_norm` of `closed_loop`.

use eha_control::EhaParams;
use eha_control::analysis::{
    GeneralisedPlant, OutputFeedbackController, closed_loop, dare, h2_norm, simulate,
};
use eha_control::controller::{ControlInput, Controller, H2Block, H2Controller, SisoStateSpace};
use eha_control::model::design::{appendix_c_continuous, zoh_dyn};
use eha_control::model::hpcs;
use eha_control::testing::input_at_rest;
use eha_test_support::{CountingAllocator, count_allocations};
use nalgebra::{DMatrix, DVector};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn input(r: f64, y: f64) -> ControlInput {
    input_at_rest(0.0, r, y)
}

fn to_rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| m.row(i).iter().copied().collect())
        .collect()
}

fn block(a: &DMatrix<f64>, b: &DMatrix<f64>, c: &DMatrix<f64>, d: &DMatrix<f64>) -> SisoStateSpace {
    SisoStateSpace::from_rows(&to_rows(a), &to_rows(b), &to_rows(c), &to_rows(d)).unwrap()
}

/// A generalised plant `xg = [xp; xr]` split into the plant, driven by u alone, and the
/// reference model, driven by w alone (the structure of (B.2)); n_p plant states.
struct Split {
    ap: DMatrix<f64>,
    bp: DVector<f64>,
    /// y = cp . xp
    cp: DVector<f64>,
    reference: SisoStateSpace,
}

fn split(g: &GeneralisedPlant, np: usize) -> Split {
    let n = g.states();
    let nr = n - np;
    let (a, b1, b2, c2) = (g.a(), g.b1(), g.b2(), g.c2());
    // The structure this relies on: no coupling between the blocks, e2 = Cr xr - Cp xp.
    assert!(a.view((0, np), (np, nr)).iter().all(|&v| v == 0.0));
    assert!(a.view((np, 0), (nr, np)).iter().all(|&v| v == 0.0));
    assert!(b1.rows(0, np).iter().all(|&v| v == 0.0));
    assert!(b2.rows(np, nr).iter().all(|&v| v == 0.0));
    assert!(g.d21().iter().all(|&v| v == 0.0));
    Split {
        ap: a.view((0, 0), (np, np)).into_owned(),
        bp: b2.rows(0, np).column(0).into_owned(),
        cp: -c2.columns(0, np).row(0).transpose(),
        reference: block(
            &a.view((np, np), (nr, nr)).into_owned(),
            &b1.rows(np, nr).into_owned(),
            &c2.columns(np, nr).into_owned(),
            &DMatrix::zeros(1, 1),
        ),
    }
}

fn run_time(reference: &SisoStateSpace, k: &OutputFeedbackController) -> H2Controller {
    H2Controller::new(reference.clone(), block(k.ak(), k.bk(), k.ck(), k.dk())).unwrap()
}

/// What the run-time controller produced in closed loop with the plant of `s`.
struct Run {
    u: Vec<f64>,
    e2: Vec<f64>,
}

/// Drives the plant of `s` with `h2` for the reference sequence `w` (the generalised plant's
/// exogenous input); measurement `y = Cp xp` from `xp = 0`.
fn run_loop(s: &Split, h2: &mut H2Controller, w: &[f64]) -> Run {
    let mut xp = DVector::zeros(s.ap.nrows());
    let (mut u, mut e2) = (Vec::new(), Vec::new());
    for &r in w {
        let y = s.cp.dot(&xp);
        let uk = h2.step(&input(r, y));
        u.push(uk);
        e2.push(h2.reference_output() - y);
        xp = &s.ap * xp + &s.bp * uk;
    }
    Run { u, e2 }
}

/// The regular H2 problem built on `g` (see the module documentation): w' = [w, d_u, v_m],
/// e1' = [e1; rho u].
fn regularised(g: &GeneralisedPlant, rho: f64, sigma_u: f64, sigma_m: f64) -> GeneralisedPlant {
    let (n, p1) = (g.states(), g.performance_outputs());
    let mut b1 = DMatrix::zeros(n, 3);
    b1.set_column(0, &g.b1().column(0));
    b1.set_column(1, &(g.b2().column(0) * sigma_u));
    let mut c1 = DMatrix::zeros(p1 + 1, n);
    c1.rows_mut(0, p1).copy_from(g.c1());
    let mut d12 = DMatrix::zeros(p1 + 1, 1);
    d12.rows_mut(0, p1).copy_from(g.d12());
    d12[(p1, 0)] = rho;
    let mut d21 = DMatrix::zeros(1, 3);
    d21[(0, 0)] = g.d21()[(0, 0)];
    d21[(0, 2)] = sigma_m;
    GeneralisedPlant::new(
        g.a().clone(),
        b1,
        g.b2().clone(),
        c1,
        g.c2().clone(),
        DMatrix::zeros(p1 + 1, 3),
        d12,
        d21,
        g.ts(),
    )
    .unwrap()
}

/// The H2-optimal controller of a regular plant with `C1' D12 = 0` and `B1 D21' = 0` (both
/// hold for the plants here): LQR gain F and Kalman gain M from two DAREs,
/// `u = -F(1 + gain_scale.0) xhat(k|k)`, `xhat(k|k) = xi + M(1 + gain_scale.1) (e2 - C2 xi)`,
/// `xi+ = A xhat(k|k) + B2 u`. `gain_scale` perturbs the optimum for the optimality check.
fn lqg(g: &GeneralisedPlant, gain_scale: (f64, f64)) -> OutputFeedbackController {
    let (a, b2, c1, c2) = (g.a(), g.b2(), g.c1(), g.c2());
    let (b1, d12, d21) = (g.b1(), g.d12(), g.d21());
    assert!((c1.transpose() * d12).iter().all(|&v| v == 0.0));
    assert!((b1 * d21.transpose()).iter().all(|&v| v == 0.0));
    let lqr = dare(a, b2, &(c1.transpose() * c1), &(d12.transpose() * d12)).unwrap();
    let kalman = dare(
        &a.transpose(),
        &c2.transpose(),
        &(b1 * b1.transpose()),
        &(d21 * d21.transpose()),
    )
    .unwrap();
    let p = &kalman.p;
    let m = p
        * c2.transpose()
        * (c2 * p * c2.transpose() + d21 * d21.transpose())
            .try_inverse()
            .unwrap();
    let f = &lqr.k * (1.0 + gain_scale.0);
    let m = m * (1.0 + gain_scale.1);
    let n = a.nrows();
    let update = DMatrix::identity(n, n) - &m * c2;
    let closed = a - b2 * &f;
    OutputFeedbackController::new(&closed * &update, &closed * &m, -&f * &update, -&f * &m).unwrap()
}

/// `max_k |a_k - b_k| / max_k |b_k|`.
fn relative_gap(a: &[f64], b: &DMatrix<f64>) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b.iter())
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

/// The HPCS problem of Appendix B at Ts = 0.03 s, its regular version and its H2 controller.
fn hpcs_design() -> (GeneralisedPlant, GeneralisedPlant, OutputFeedbackController) {
    let g = hpcs::generalised_zoh(hpcs::TS_APPENDIX_B).unwrap();
    // rho: 1 V of control costs as much as 0.1 V of tracking error; unit input disturbance,
    // 10 mV measurement noise. (rho = 0.01 gives a loop that a 10 % larger LQR gain, or a
    // sample held one period in seven, destabilises: Ts = 0.03 s puts the Nyquist frequency,
    // 105 rad/s, below the plant's 110 rad/s.)
    let reg = regularised(&g, 0.1, 1.0, 1e-2);
    let k = lqg(&reg, (0.0, 0.0));
    (g, reg, k)
}

#[test]
fn hpcs_h2_design_run_reproduces_the_analysis_simulation() {
    let (g, reg, k) = hpcs_design();
    let cl = closed_loop(&g, &k).unwrap();
    let rho = cl.spectral_radius().unwrap();
    println!(
        "HPCS LQG: closed-loop spectral radius {rho:.4}, controller order {}",
        k.order()
    );
    assert!(rho < 1.0);

    // The design is H2-optimal for the regular problem: scaling either gain gives a larger
    // norm (an independent check that what runs below is a real H2 design). The Kalman gain
    // is scaled up by 1 % only: +5 % already puts a pole at |z| = 1.015.
    let optimum = h2_norm(&closed_loop(&reg, &k).unwrap()).unwrap();
    for scale in [(0.05, 0.0), (-0.05, 0.0), (0.0, 0.01), (0.0, -0.05)] {
        let other = closed_loop(&reg, &lqg(&reg, scale)).unwrap();
        let other = h2_norm(&other).unwrap_or(f64::INFINITY);
        println!("H2 norm at the optimum {optimum:.6e}, gains scaled {scale:?}: {other:.6e}");
        assert!(other > optimum);
    }

    let w = hpcs::test_input_series(hpcs::TS_APPENDIX_B, 8.0).unwrap();
    let trace = simulate(&g, &k, &w).unwrap();
    let s = split(&g, 3);
    let mut h2 = run_time(&s.reference, &k);
    let w_row: Vec<f64> = w.iter().copied().collect();
    let run = run_loop(&s, &mut h2, &w_row);
    let (gap_u, gap_e2) = (
        relative_gap(&run.u, &trace.u),
        relative_gap(&run.e2, &trace.e2),
    );
    let peak_u = run.u.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    println!("HPCS (B.9) input: peak |u| {peak_u:.3} V");
    println!("HPCS: relative gap to analysis::simulate: u {gap_u:.2e}, e2 {gap_e2:.2e}");
    // Only the summation order differs (dot products vs the generalised plant's C2 row).
    assert!(gap_u < 1e-12 && gap_e2 < 1e-12);
}

#[test]
fn hpcs_constant_reference_is_tracked_with_zero_error() {
    // The HPCS plant integrates (a pole at s = 0), so the unity loop on e2 is type 1 and a
    // constant reference leaves no error; the error decays at least like rho^k.
    let (g, _, k) = hpcs_design();
    let rho = closed_loop(&g, &k).unwrap().spectral_radius().unwrap();
    let steps = (-12.0 / rho.log10()).ceil() as usize; // rho^steps < 1e-12
    let s = split(&g, 3);
    let mut h2 = run_time(&s.reference, &k);
    let w: Vec<f64> = (0..steps + 200)
        .map(|k| if k == 0 { 0.0 } else { 1.0 })
        .collect();
    let run = run_loop(&s, &mut h2, &w);
    let last = run.e2.last().copied().unwrap();
    println!(
        "HPCS: {} steps, last e2 {last:.2e} V, yr {}",
        w.len(),
        h2.reference_output()
    );
    // Transients are O(1) V (yr goes to 0.5 V); 1e-9 leaves margin above rho^steps ~ 1e-12.
    assert!(last.abs() < 1e-9);
    assert!((h2.reference_output() - 0.5).abs() < 1e-9); // DC gain 0.5 of yr = 0.5 xr
}

/// The EHA problem as eha-synth builds it (control/synth/src/h2/eha.rs): Appendix C model,
/// first-order unit-DC-gain reference model with the pump-matched bandwidth 13.7 rad/s,
/// e1 = [yr - y; rho u] with rho = 1e-4 m/V, exact ZOH at 1 ms.
fn eha_plant(a_ref: f64, rho: f64, ts: f64) -> GeneralisedPlant {
    let model = appendix_c_continuous(&EhaParams::THESIS).unwrap();
    let mut ag = DMatrix::zeros(4, 4);
    ag.view_mut((0, 0), (3, 3)).copy_from(&model.a);
    ag[(3, 3)] = -a_ref;
    let mut bg = DMatrix::zeros(4, 2);
    bg[(3, 0)] = a_ref;
    bg.view_mut((0, 1), (3, 1)).copy_from(&model.b);
    let (ad, bd) = zoh_dyn(&ag, &bg, ts).unwrap();
    let mut c2 = DMatrix::zeros(1, 4);
    c2.view_mut((0, 0), (1, 3)).copy_from(&(-model.c));
    c2[(0, 3)] = 1.0;
    let mut c1 = DMatrix::zeros(2, 4);
    c1.row_mut(0).copy_from(&c2.row(0));
    let mut d12 = DMatrix::zeros(2, 1);
    d12[(1, 0)] = rho;
    GeneralisedPlant::new(
        ad,
        bd.columns(0, 1).into_owned(),
        bd.columns(1, 1).into_owned(),
        c1,
        c2,
        DMatrix::zeros(2, 1),
        d12,
        DMatrix::zeros(1, 1),
        ts,
    )
    .unwrap()
}

#[test]
fn eha_h2_design_in_the_loop() {
    let (a_ref, ts) = (EhaParams::THESIS.max_speed() / 0.01, 1e-3);
    let g = eha_plant(a_ref, 1e-4, ts);
    // Input disturbance 0.1 V, measurement noise 1 um (the encoder's order of magnitude).
    // Input disturbance 1000 V, measurement noise 1 um. The filter must credit a lasting e2
    // to the plant rather than to the reference model: with 0.1 V the slowest closed-loop
    // pole is 1 - 1.4e-6 and 15 % of a step is still left after 1.5 s; the pole moves in
    // roughly as sigma_u (0.99 at 1000 V, peak 6.8 V on the 10 mm step).
    let reg = regularised(&g, 1e-4, 1e3, 1e-6);
    let k = lqg(&reg, (0.0, 0.0));
    let rho = closed_loop(&g, &k).unwrap().spectral_radius().unwrap();
    println!("EHA LQG: closed-loop spectral radius {rho:.6}");
    assert!(rho < 1.0);

    let s = split(&g, 3);
    // The reference block read back from the generalised plant is the ZOH of the lag.
    let e = (-a_ref * ts).exp();
    assert!((s.reference.a()[(0, 0)] - e).abs() < 1e-14);
    assert!((s.reference.b()[0] - (1.0 - e)).abs() < 1e-14);

    // 10 mm quasi-step at k = 1, held 1.5 s, then a 2 mm/s ramp down.
    let n = 3000;
    let w: Vec<f64> = (0..n)
        .map(|k| match k {
            0 => 0.0,
            1..1500 => 0.01,
            _ => 0.01 - 2e-3 * ts * (k - 1500) as f64,
        })
        .collect();
    let w_row = DMatrix::from_row_slice(1, n, &w);
    let trace = simulate(&g, &k, &w_row).unwrap();
    let mut h2 = run_time(&s.reference, &k);
    let run = run_loop(&s, &mut h2, &w);
    let (gap_u, gap_e2) = (
        relative_gap(&run.u, &trace.u),
        relative_gap(&run.e2, &trace.e2),
    );
    let peak_u = run.u.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    println!(
        "EHA: peak |u| {peak_u:.3} V; gap to analysis::simulate: u {gap_u:.2e}, e2 {gap_e2:.2e}"
    );
    assert!(gap_u < 1e-12 && gap_e2 < 1e-12);
    // Held step: the integrating plant leaves no steady error; after 1.5 s the transient is
    // down to about rho^1499 * 10 mm = 5e-9 m. 1e-7 m (the encoder's order of resolution)
    // leaves a factor 20 for the modal constants.
    let e_step = run.e2[1499];
    println!(
        "EHA: e2 at the end of the held step {e_step:.2e} m, rho^1499 = {:.1e}",
        rho.powi(1499)
    );
    assert!(rho.powi(1499) < 1e-6);
    assert!(e_step.abs() < 1e-7);
}

/// A plant without an integrator (first-order lag, DC gain 1) needs the controller's
/// integrator: PI `xk+ = xk + e2`, `u = 0.2 xk + 0.5 e2`, HPCS-like reference (DC gain 0.5).
#[test]
fn integrating_controller_removes_the_steady_error() {
    let ts: f64 = 0.03;
    let ar = (-ts).exp();
    #[rustfmt::skip]
    let g = GeneralisedPlant::new(
        DMatrix::from_row_slice(2, 2, &[0.9, 0.0, 0.0, ar]),
        DMatrix::from_row_slice(2, 1, &[0.0, 1.0 - ar]),
        DMatrix::from_row_slice(2, 1, &[0.1, 0.0]),
        DMatrix::from_row_slice(1, 2, &[-1.0, 0.5]),
        DMatrix::from_row_slice(1, 2, &[-1.0, 0.5]),
        DMatrix::zeros(1, 1),
        DMatrix::zeros(1, 1),
        DMatrix::zeros(1, 1),
        ts,
    )
    .unwrap();
    let k = OutputFeedbackController::new(
        DMatrix::from_element(1, 1, 1.0),
        DMatrix::from_element(1, 1, 1.0),
        DMatrix::from_element(1, 1, 0.2),
        DMatrix::from_element(1, 1, 0.5),
    )
    .unwrap();
    let rho = closed_loop(&g, &k).unwrap().spectral_radius().unwrap();
    assert!(rho < 1.0);
    let steps = (-12.0 / rho.log10()).ceil() as usize;
    let s = split(&g, 1);
    let mut h2 = run_time(&s.reference, &k);
    let w: Vec<f64> = (0..steps + 100)
        .map(|k| if k == 0 { 0.0 } else { 2.0 })
        .collect();
    let run = run_loop(&s, &mut h2, &w);
    let trace = simulate(&g, &k, &DMatrix::from_row_slice(1, w.len(), &w)).unwrap();
    let gap = relative_gap(&run.u, &trace.u);
    let last = run.e2.last().copied().unwrap();
    println!(
        "PI on a lag: rho {rho:.4}, {} steps, last e2 {last:.2e}, gap {gap:.2e}",
        w.len()
    );
    assert!(gap < 1e-12);
    assert!(last.abs() < 1e-9); // rho^steps < 1e-12 of an O(1) transient
    // y settles at yr = 0.5 r, and u at the lag's DC input 0.5 r / 1.
    assert!((h2.reference_output() - 1.0).abs() < 1e-9);
    assert!((run.u.last().unwrap() - 1.0).abs() < 1e-9);
}

#[test]
fn bumpless_switch_in_the_loop_gives_u_now_then_tracks() {
    let (g, _, k) = hpcs_design();
    let s = split(&g, 3);
    let mut h2 = run_time(&s.reference, &k);
    // Some other controller held the plant at y = 0.3 V with u = 0 (the plant integrates).
    let mut xp = DVector::zeros(3);
    xp[2] = 0.3 / s.cp[2];
    let y = s.cp.dot(&xp);
    let (r, u_now) = (0.8, 0.25);
    let i = input(r, y);
    h2.init_bumpless(&i, u_now);
    assert!((h2.reference_output() - 0.4).abs() < 1e-12); // yr = 0.5 r at rest
    let u = h2.step(&i);
    println!("bumpless: first command {u} for u_now {u_now}");
    assert!((u - u_now).abs() < 1e-9);
    xp = &s.ap * xp + &s.bp * u;
    let rho = closed_loop(&g, &k).unwrap().spectral_radius().unwrap();
    let steps = (-12.0 / rho.log10()).ceil() as usize;
    let mut e2 = f64::NAN;
    for _ in 0..steps {
        let y = s.cp.dot(&xp);
        let u = h2.step(&input(r, y));
        e2 = h2.reference_output() - y;
        xp = &s.ap * xp + &s.bp * u;
    }
    println!("bumpless: e2 after {steps} steps {e2:.2e}");
    assert!(e2.abs() < 1e-9);
}

#[test]
fn missing_samples_in_the_loop_keep_the_command_finite() {
    let (g, _, k) = hpcs_design();
    let s = split(&g, 3);
    let mut h2 = run_time(&s.reference, &k);
    let mut xp = DVector::zeros(3);
    for j in 0..400 {
        let y = s.cp.dot(&xp);
        let measured = if j % 7 == 3 { f64::NAN } else { y };
        let u = h2.step(&input(if j == 0 { 0.0 } else { 1.0 }, measured));
        assert!(u.is_finite(), "{j}");
        xp = &s.ap * xp + &s.bp * u;
    }
    // A hold of one sample in seven still settles: within 0.1 % of the 0.5 V yr after 12 s.
    let e2 = h2.reference_output() - s.cp.dot(&xp);
    println!("with 1/7 samples missing: e2 after 400 steps {e2:.2e}");
    assert!(e2.abs() < 1e-3);
}

#[test]
fn step_and_bumpless_init_do_not_allocate() {
    let rows8 = |v: f64| vec![vec![v; 8]; 8];
    let a8: Vec<Vec<f64>> = (0..8)
        .map(|i| (0..8).map(|j| if i == j { 0.5 } else { 0.01 }).collect())
        .collect();
    let reference =
        SisoStateSpace::from_rows(&a8, &vec![vec![0.1]; 8], &[vec![0.2; 8]], &[vec![0.0]]).unwrap();
    let controller =
        SisoStateSpace::from_rows(&a8, &vec![vec![1.0]; 8], &rows8(0.3)[..1], &[vec![0.7]])
            .unwrap();
    let mut h2 = H2Controller::new(reference, controller).unwrap();
    let inputs: Vec<ControlInput> = (0..1000)
        .map(|k| input(1e-3 * k as f64, if k % 10 == 0 { f64::NAN } else { 0.0 }))
        .collect();
    let (sum, allocations) = count_allocations(|| {
        let mut sum = 0.0;
        for (k, i) in inputs.iter().enumerate() {
            if k % 100 == 50 {
                h2.init_bumpless(i, 1.0);
            }
            sum += h2.step(i);
        }
        h2.reset();
        sum
    });
    assert!(sum.is_finite());
    assert_eq!(allocations, 0, "allocations in 1000 steps");
}

#[test]
fn errors_name_the_block_for_the_daemon() {
    let e = SisoStateSpace::from_rows(&[vec![0.5]], &[vec![f64::NAN]], &[vec![1.0]], &[vec![0.0]])
        .map_err(|e| e.in_block(H2Block::ReferenceModel))
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "reference_model.b[0][0] = NaN: expected a finite number"
    );
}
