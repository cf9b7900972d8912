//! Wall time of every `eha-synth` method (design plus independent verification) on the EHA
//! and the HPCS, and the slowest single SDP of the iterative ones (CCL).
//!
//! `cargo bench -p eha-synth --bench methods`

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::Criterion;
use eha_config::{Config, HpcsConfig};
use eha_control::model::nonlinear_d::Discretisation;
use eha_synth::hinf::{CclDesignSettings, HinfLog, HinfProblem, HinfWeights, hinf_pi_ff_ccl};
use eha_synth::tool::{Options, Target, synthesise};

fn targets() -> Vec<(String, Target)> {
    let mut hpcs_fast = HpcsConfig::embedded_default();
    hpcs_fast.hpcs.ts = 0.003;
    vec![
        (
            "eha".into(),
            Target::Eha(Box::new(Config::embedded_default())),
        ),
        (
            "hpcs-0.03".into(),
            Target::Hpcs(HpcsConfig::embedded_default()),
        ),
        ("hpcs-0.003".into(), Target::Hpcs(hpcs_fast)),
    ]
}

fn main() {
    let mut c = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .configure_from_args();
    let options = Options::default();
    for (name, target) in targets() {
        for method in target.methods() {
            c.bench_function(&format!("{name}/{}", method.name()), |b| {
                b.iter(|| black_box(synthesise(&target, *method, &options).unwrap()))
            });
        }
    }
    c.final_summary();

    // Every EHA method once, as `eha-synth --method all` runs them.
    let eha = Target::Eha(Box::new(Config::embedded_default()));
    let start = Instant::now();
    for method in eha.methods() {
        synthesise(&eha, *method, &options).unwrap();
    }
    println!(
        "all {} EHA methods in sequence: {:.3} s",
        eha.methods().len(),
        start.elapsed().as_secs_f64()
    );

    // The CCL design's SDPs one by one.
    let config = Config::embedded_default();
    let problem = HinfProblem::appendix_c(
        &config.eha_params(),
        config.period(),
        Discretisation::ExactZoh,
        HinfWeights::default(),
    )
    .unwrap();
    let d = hinf_pi_ff_ccl(&problem, &CclDesignSettings::default()).unwrap();
    if let HinfLog::Ccl(log) = &d.log {
        let times: Vec<Duration> = log
            .outer
            .iter()
            .flat_map(|o| o.steps.iter().map(|s| s.solve_time))
            .collect();
        let max = times.iter().max().copied().unwrap_or_default();
        let sum: Duration = times.iter().sum();
        println!(
            "hinf-ccl: {} SDPs in the log ({} solved in all), slowest {:.2} ms, mean {:.2} ms",
            times.len(),
            log.sdp_solves,
            max.as_secs_f64() * 1e3,
            sum.as_secs_f64() * 1e3 / times.len().max(1) as f64
        );
    }
}
