//! Sliding-surface designs of Appendix D on the EHA: the thesis's surface, Theorem 1 by CCL,
//! the decay-rate surface, the LQR baseline, the reaching-law figures and solve times.
//!
//! `cargo run --release -p eha-synth --example smc`

use std::time::{Duration, Instant};

use eha_control::EhaParams;
use eha_synth::smc::{
    DesignModel, LqrWeights, SurfaceDesign, SurfaceSettings, decay_rate_surface, given_surface,
    lqr_surface, per_sample_gain, robust_surface_theorem1,
};
use nalgebra::{RowVector2, Vector3};

const TS: f64 = 1e-3;
const RUNS: usize = 20;

/// Median wall time of `RUNS` calls, and the last result.
fn timed<T>(mut f: impl FnMut() -> T) -> (T, Duration) {
    let mut times = Vec::with_capacity(RUNS);
    let mut out = None;
    for _ in 0..RUNS {
        let t0 = Instant::now();
        out = Some(f());
        times.push(t0.elapsed());
    }
    times.sort();
    (out.expect("RUNS > 0"), times[RUNS / 2])
}

fn describe(label: &str, d: &SurfaceDesign, time: Duration) {
    let eig: Vec<String> = d
        .sliding_eigenvalues
        .iter()
        .map(|z| {
            if z.im.abs() < 1e-12 {
                format!("{:.5}", z.re)
            } else {
                format!("{:.5}{:+.5}i (|z| {:.5})", z.re, z.im, z.norm())
            }
        })
        .collect();
    println!(
        "{label:<34} C = [{:>10.2} {:>8.3}]  per-sample |C| {:.4}  eig {}  robust rho {:.6}  Thm1 cert {}  ({} {:.3} ms)",
        d.c[0],
        d.c[1],
        per_sample_gain(&d.c, TS),
        eig.join(", "),
        d.robust_spectral_radius,
        d.theorem1.map_or("none".into(), |c| format!(
            "d18 max eig {:.2e}",
            c.d18_max_eigenvalue
        )),
        d.model.as_str(),
        time.as_secs_f64() * 1e3,
    );
    if let Some(s) = d.solver {
        println!(
            "{:<34} solver {:?}, {} iterations, r_prim {:.1e}, r_dual {:.1e}, worst check {:.1e}, clarabel {:.3} ms",
            "",
            s.status,
            s.iterations,
            s.r_prim,
            s.r_dual,
            s.worst_violation,
            s.solver_time.as_secs_f64() * 1e3
        );
    }
}

fn main() {
    let p = EhaParams::THESIS;
    let s = SurfaceSettings::default();
    let thesis_c = RowVector2::new(1378.1, 170.3);

    println!("== thesis surface C = [1378.1 170.3] (D.40)");
    for model in [DesignModel::Euler, DesignModel::Zoh] {
        let (d, t) = timed(|| given_surface(&p, TS, model, thesis_c, &s).expect("thesis C"));
        describe(&format!("given ({})", model.as_str()), &d, t);
    }

    println!("\n== Theorem 1 (D.18)-(D.19) by CCL");
    for model in [DesignModel::Euler, DesignModel::Zoh] {
        let (d, t) = timed(|| robust_surface_theorem1(&p, TS, model, &s).expect("Theorem 1"));
        describe(&format!("theorem1 ({})", model.as_str()), &d, t);
        let log = d.ccl_log.as_ref().expect("CCL log");
        let cert = d.theorem1.expect("certificate");
        println!(
            "{:<34} CCL stop {:?} after {} step(s); trace(PY)-n {:.3e}; (D.18) at CCL point {:.3e}; psi {:.3e}",
            "",
            log.stop,
            log.steps.len(),
            log.trace_gap,
            log.d18_max_eigenvalue,
            cert.psi
        );
        for st in &log.steps {
            println!(
                "{:<38} step {}: objective {:?}, trace gap {:.3e}, {:?}, {} ipm its, {:.3} ms, accepted {}",
                "",
                st.iteration,
                st.objective,
                st.trace_gap,
                st.status,
                st.solver_iterations,
                st.solve_time.as_secs_f64() * 1e3,
                st.accepted
            );
        }
    }

    println!("\n== decay-rate surface |z| < rho, minimum per-sample gain");
    for model in [DesignModel::Zoh, DesignModel::Euler] {
        for rho in [0.995, 0.99148, 0.98, 0.95, 0.9, 0.8] {
            let (d, t) = timed(|| decay_rate_surface(&p, TS, model, rho, &s).expect("decay"));
            describe(&format!("rho = {rho} ({})", model.as_str()), &d, t);
        }
    }
    for (model, rho, gain) in [
        (DesignModel::Euler, 0.5, 0.5),
        (DesignModel::Euler, 0.0, 1.0),
    ] {
        let region = eha_synth::smc::DiscRegion {
            center: 0.0,
            radius: rho,
            max_gain: Some(gain),
        };
        let (r, t) = timed(|| eha_synth::smc::disc_region_surface(&p, TS, model, &region, &s));
        println!(
            "infeasible request rho = {rho}, per-sample gain <= {gain} ({}): {} ({:.3} ms)",
            model.as_str(),
            r.expect_err("infeasible"),
            t.as_secs_f64() * 1e3
        );
    }

    println!("\n== LQR baseline (Wang 2008 style), Q = diag(1378.1^2, 170.3^2 - 2*1378.1), r = 1");
    for model in [DesignModel::Euler, DesignModel::Zoh] {
        let (d, t) = timed(|| lqr_surface(&p, TS, model, &LqrWeights::default(), &s).expect("LQR"));
        describe(&format!("lqr ({})", model.as_str()), &d, t);
    }

    println!("\n== reaching law (D.26)-(D.29) for the thesis C, ZOH model");
    let d = given_surface(&p, TS, DesignModel::Zoh, thesis_c, &s).expect("thesis C");
    let r = d.reaching;
    println!(
        "q {} eps {} 1 - Ts q {} band eps Ts/(1 - Ts q) {:.4e} (D.39); B2 {:.5}; Cbar J G {:.5}",
        r.q, r.epsilon, r.decay, r.band, r.b2, r.alpha_gain
    );
    println!(
        "envelope: |v| <= {:.4} m/s, |a| <= {:.2} m/s^2, |e_x| <= {} m, |e_v| <= {:.4}, |e_a| <= {:.2}",
        r.envelope.max_speed,
        r.envelope.max_acceleration,
        r.envelope.max_position_error,
        r.envelope.max_speed_error,
        r.envelope.max_acceleration_error
    );
    println!(
        "envelope bounds: alpha in [{:.4}, {:.4}], beta in [{:.4}, {:.4}] (units of S, m/s^2 per step)",
        r.alpha_bounds.lower, r.alpha_bounds.upper, r.beta_bounds.lower, r.beta_bounds.upper
    );
    println!(
        "(D.35) crossing needs alpha_d + beta_d < {:.3e}; envelope gives {:.3e}: {}",
        r.crossing_limit,
        r.envelope_uncertainty(),
        if r.crosses_every_step(r.envelope_uncertainty()) {
            "holds"
        } else {
            "violated"
        }
    );
    for (x, xe) in [
        (Vector3::new(0.0, 0.02, 0.5), Vector3::new(1e-4, 1e-3, 0.1)),
        (Vector3::new(0.0, 0.1, 5.0), Vector3::new(1e-3, 1e-2, 1.0)),
    ] {
        let (a, b) = (r.alpha_bounds_at(&xe), r.beta_bounds_at(&x));
        println!(
            "at x = [{} {} {}], x_e = [{} {} {}]: alpha0 {:.3e} alpha_d {:.3e}; beta0 {:.4e} beta_d {:.4e}",
            x[0],
            x[1],
            x[2],
            xe[0],
            xe[1],
            xe[2],
            a.mid(),
            a.half_width(),
            b.mid(),
            b.half_width()
        );
    }

    println!("\n== full SMC synthesis (Theorem 1 + decay 0.95 + LQR, ZOH), median of {RUNS}");
    let (_, t) = timed(|| {
        let a = robust_surface_theorem1(&p, TS, DesignModel::Zoh, &s).expect("Theorem 1");
        let b = decay_rate_surface(&p, TS, DesignModel::Zoh, 0.95, &s).expect("decay");
        let c = lqr_surface(&p, TS, DesignModel::Zoh, &LqrWeights::default(), &s).expect("LQR");
        [a.c, b.c, c.c]
    });
    println!("total {:.3} ms", t.as_secs_f64() * 1e3);
}
