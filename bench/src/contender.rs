//! The controllers compared: the built-in ones (gains from the configuration) and any run
//! from a gains file (`--gains NAME=FILE`).

use std::path::{Path, PathBuf};

use eha_config::{ControllerKind, GainsFile};

/// One controller to run in every scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Contender {
    /// Name in tables, plots and `--controllers` (e.g. `rsmc`, or the NAME of `--gains`).
    pub label: String,
    /// The controller kind `ehad --controller` runs.
    pub kind: ControllerKind,
    /// Gains file passed to `ehad --gains`; None: the configuration's gains.
    pub gains: Option<PathBuf>,
    /// What it is, for the report.
    pub description: String,
}

/// A controller of the comparison, or why it is left out.
#[derive(Debug, Clone, PartialEq)]
pub enum Entry {
    /// Runs in every scenario.
    Run(Contender),
    /// Left out of every scenario.
    Skipped {
        /// The label it would have had.
        label: String,
        /// Why (e.g. a gains file that does not load).
        reason: String,
    },
}

impl Entry {
    /// The label, run or skipped.
    pub fn label(&self) -> &str {
        match self {
            Entry::Run(c) => &c.label,
            Entry::Skipped { label, .. } => label,
        }
    }
}

/// A `--gains NAME=FILE` argument, split and loaded (the file names its controller).
pub fn gains_contender(arg: &str) -> Result<Contender, String> {
    let (label, path) = arg
        .split_once('=')
        .filter(|(l, p)| !l.is_empty() && !p.is_empty())
        .ok_or_else(|| format!("--gains {arg:?}: expected NAME=FILE"))?;
    if !label
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(format!(
            "--gains {arg:?}: NAME {label:?} may use only A-Z a-z 0-9 _ - (it names files)"
        ));
    }
    let file = GainsFile::load(Path::new(path)).map_err(|e| format!("--gains {label}: {e}"))?;
    let kind = file.gains.controller();
    Ok(Contender {
        label: label.to_string(),
        kind,
        gains: Some(PathBuf::from(path)),
        description: format!(
            "{} with gains from {path} (method {})",
            kind.name(),
            file.meta.method
        ),
    })
}

/// The comparison's controllers: the built-in ones in thesis order, with `extra` (from gains
/// files) after hinf_pi_ff. H2 has no built-in gains: it runs only from a gains file, and is
/// listed as skipped otherwise.
pub fn entries(extra: &[Contender]) -> Vec<Entry> {
    let builtin = |kind: ControllerKind, description: &str| {
        Entry::Run(Contender {
            label: kind.name().to_string(),
            kind,
            gains: None,
            description: description.to_string(),
        })
    };
    let mut out = vec![builtin(
        ControllerKind::HinfPiFf,
        "H-inf PI + feedforward (C.10), the thesis's K = [2428.6 20.2 2.8e4]",
    )];
    out.extend(extra.iter().cloned().map(Entry::Run));
    out.push(builtin(
        ControllerKind::Pid,
        "PID, the configuration's gains",
    ));
    if !extra.iter().any(|c| c.kind == ControllerKind::H2) {
        out.push(Entry::Skipped {
            label: "h2".into(),
            reason: "needs a gains file: `eha-synth --method h2 --out h2.toml`, then \
                     `--gains h2=h2.toml`"
                .into(),
        });
    }
    out.push(builtin(
        ControllerKind::Rsmc,
        "robust discrete SMC (D.16)/(D.26), thesis surface C = [1378.1 170.3], reference feedforward",
    ));
    out.push(builtin(
        ControllerKind::WangSmc,
        "Wang 2008-style SMC: LQR surface, nominal friction only",
    ));
    out
}

/// Keeps the entries named in `only` (in the order of `entries`); an unknown name is an error
/// listing the known ones.
pub fn select(entries: Vec<Entry>, only: Option<&[String]>) -> Result<Vec<Entry>, String> {
    let Some(only) = only else {
        return Ok(entries);
    };
    let known: Vec<&str> = entries.iter().map(Entry::label).collect();
    if let Some(bad) = only.iter().find(|n| !known.contains(&n.as_str())) {
        return Err(format!(
            "--controllers: unknown controller {bad:?}: expected some of {}",
            known.join(", ")
        ));
    }
    Ok(entries
        .into_iter()
        .filter(|e| only.iter().any(|n| n == e.label()))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_list_skips_h2_without_a_gains_file() {
        let e = entries(&[]);
        let labels: Vec<_> = e.iter().map(Entry::label).collect();
        assert_eq!(labels, ["hinf_pi_ff", "pid", "h2", "rsmc", "wang_smc"]);
        assert!(matches!(&e[2], Entry::Skipped { reason, .. } if reason.contains("eha-synth")));
    }

    #[test]
    fn an_h2_gains_file_replaces_the_skipped_entry() {
        let h2 = Contender {
            label: "h2syn".into(),
            kind: ControllerKind::H2,
            gains: Some("h2.toml".into()),
            description: String::new(),
        };
        let e = entries(&[h2]);
        let labels: Vec<_> = e.iter().map(Entry::label).collect();
        assert_eq!(labels, ["hinf_pi_ff", "h2syn", "pid", "rsmc", "wang_smc"]);
        assert!(e.iter().all(|x| matches!(x, Entry::Run(_))));
    }

    #[test]
    fn selection_keeps_order_and_names_unknown_controllers() {
        let only = ["wang_smc".to_string(), "pid".to_string()];
        let e = select(entries(&[]), Some(&only)).unwrap();
        let labels: Vec<_> = e.iter().map(Entry::label).collect();
        assert_eq!(labels, ["pid", "wang_smc"]);
        let err = select(entries(&[]), Some(&["fuzzy".to_string()])).unwrap_err();
        assert!(err.contains("\"fuzzy\"") && err.contains("rsmc"), "{err}");
    }

    #[test]
    fn bad_gains_arguments_are_clear_errors() {
        let e = gains_contender("nofile").unwrap_err();
        assert!(e.contains("NAME=FILE"), "{e}");
        let e = gains_contender("a b=x.toml").unwrap_err();
        assert!(e.contains("\"a b\""), "{e}");
        let e = gains_contender("syn=/nonexistent/gains.toml").unwrap_err();
        assert!(
            e.contains("syn") && e.contains("/nonexistent/gains.toml"),
            "{e}"
        );
    }
}
