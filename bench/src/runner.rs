//! Runs `ehad` (which starts `eha-sim`) once per scenario and controller, as separate
//! processes, up to N at a time. A run that fails is reported with ehad's message; it never
//! stops the others.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use eha_config::Config;

use crate::contender::Contender;
use crate::series::Series;

/// The binaries a comparison starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Binaries {
    /// The `ehad` executable.
    pub ehad: PathBuf,
    /// The `eha-sim` executable `ehad --sim-bin` starts.
    pub sim: PathBuf,
}

impl Binaries {
    /// `ehad` and `eha-sim` next to the running executable (cargo puts a workspace's binaries
    /// in one directory; test executables sit one level down, in deps/).
    pub fn next_to_current_exe() -> Binaries {
        let exe = std::env::current_exe().unwrap_or_default();
        let dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
        let find = |name: &str| {
            let candidates = [dir.join(name), dir.join("..").join(name)];
            candidates
                .iter()
                .find(|p| p.exists())
                .cloned()
                .unwrap_or_else(|| candidates[0].clone())
        };
        Binaries {
            ehad: find("ehad"),
            sim: find("eha-sim"),
        }
    }

    /// Both binaries exist, or an error saying how to build them.
    pub fn check(&self) -> Result<(), String> {
        for (name, p) in [("ehad", &self.ehad), ("eha-sim", &self.sim)] {
            if !p.is_file() {
                return Err(format!(
                    "{name} not found at {} (build it: `cargo build --release -p eha-daemon -p eha-sim`, \
                     or pass --{})",
                    p.display(),
                    if name == "ehad" { "ehad" } else { "sim-bin" }
                ));
            }
        }
        Ok(())
    }
}

/// A finished run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunData {
    /// The recording's columns.
    pub series: Series,
    /// The loop stopped on a fault (ehad's text); the recording up to it is kept.
    pub fault: Option<String>,
    /// Wall time of the ehad process [s].
    pub wall_s: f64,
    /// Where ehad wrote run.csv, run.svg, summary.json.
    pub dir: PathBuf,
}

/// What came of one run.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Boxed: a run's columns make it far larger than a failure's message.
    Done(Box<RunData>),
    /// ehad refused or failed (its message).
    Failed(String),
}

impl Outcome {
    /// The run's data, if it produced any.
    pub fn data(&self) -> Option<&RunData> {
        match self {
            Outcome::Done(d) => Some(d),
            Outcome::Failed(_) => None,
        }
    }
}

/// One run to make.
#[derive(Debug, Clone)]
pub struct Job {
    /// The controller to run.
    pub contender: Contender,
    /// The full run configuration (lockstep, its own instance).
    pub config: Config,
    /// ehad's output directory.
    pub dir: PathBuf,
}

/// An iceoryx2 instance name no other run of this process (or another process) uses:
/// 1 to 64 characters of A-Z a-z 0-9 _ -.
pub fn instance_name(tag: &str) -> String {
    static N: AtomicUsize = AtomicUsize::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    let clean: String = tag
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let mut s = format!("b{}-{n}-{clean}", std::process::id());
    s.truncate(64);
    s
}

/// Strips ANSI colour sequences (tracing colours its output).
fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// The part of ehad's stderr that says why it failed: its `ehad:` lines, else the last lines.
pub fn failure_message(stderr: &str, status: &str) -> String {
    let text = strip_ansi(stderr);
    let own: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("ehad:"))
        .map(|l| l.trim_start_matches("ehad:").trim())
        .collect();
    if !own.is_empty() {
        return own.join("; ");
    }
    let tail: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let from = tail.len().saturating_sub(3);
    if tail.is_empty() {
        format!("ehad exited with {status} and printed nothing")
    } else {
        format!("ehad exited with {status}: {}", tail[from..].join(" | "))
    }
}

/// Longest a run may take before it is killed: generous against the ~100x real time of a
/// release build, so only a hung process hits it.
fn deadline(duration_s: f64) -> Duration {
    Duration::from_secs_f64(60.0 + 20.0 * duration_s)
}

/// Runs one job to completion.
pub fn run_one(bins: &Binaries, job: &Job) -> Outcome {
    match try_run(bins, job) {
        Ok(o) => o,
        Err(message) => Outcome::Failed(message),
    }
}

fn try_run(bins: &Binaries, job: &Job) -> Result<Outcome, String> {
    std::fs::create_dir_all(&job.dir)
        .map_err(|e| format!("cannot create {}: {e}", job.dir.display()))?;
    let input = job.dir.join("input.toml");
    std::fs::write(&input, job.config.to_toml_string())
        .map_err(|e| format!("cannot write {}: {e}", input.display()))?;
    let duration = job.config.run.duration.to_string();
    let mut cmd = Command::new(&bins.ehad);
    cmd.arg("--config")
        .arg(&input)
        .args(["--mode", "lockstep", "--duration", &duration])
        .args(["--controller", job.contender.kind.name()]);
    if let Some(g) = &job.contender.gains {
        cmd.arg("--gains").arg(g);
    }
    cmd.arg("--out")
        .arg(&job.dir)
        .arg("--sim-bin")
        .arg(&bins.sim)
        .arg("--json")
        .env("RUST_LOG", "warn")
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let started = Instant::now();
    let mut child = cmd
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", bins.ehad.display()))?;
    // Drain both pipes on their own threads so that a chatty child never blocks on a full pipe.
    let drain = |pipe: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut s = String::new();
            if let Some(mut p) = pipe {
                let _ = p.read_to_string(&mut s);
            }
            s
        })
    };
    let out_t = drain(
        child
            .stdout
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let err_t = drain(
        child
            .stderr
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let limit = deadline(job.config.run.duration);
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break Ok(status),
            Ok(None) if started.elapsed() < limit => std::thread::sleep(Duration::from_millis(5)),
            Ok(None) => {
                let _ = child.kill();
                let _ = child.wait();
                break Err(format!("ehad did not finish within {limit:?}; killed"));
            }
            Err(e) => break Err(format!("cannot wait for ehad: {e}")),
        }
    };
    let wall_s = started.elapsed().as_secs_f64();
    let _stdout = out_t.join().unwrap_or_default();
    let stderr = err_t.join().unwrap_or_default();
    let status = status?;
    let csv = job.dir.join("run.csv");
    let summary = job.dir.join("summary.json");
    // A run that stopped on a fault still wrote its files: keep them, with the fault.
    let wrote_files = summary.is_file() && csv.is_file();
    if !status.success() && !wrote_files {
        return Ok(Outcome::Failed(failure_message(
            &stderr,
            &status.to_string(),
        )));
    }
    let fault = read_fault(&summary)?;
    if !status.success() && fault.is_none() {
        return Ok(Outcome::Failed(failure_message(
            &stderr,
            &status.to_string(),
        )));
    }
    let series = Series::load(&csv)?;
    Ok(Outcome::Done(Box::new(RunData {
        series,
        fault,
        wall_s,
        dir: job.dir.clone(),
    })))
}

fn read_fault(summary: &Path) -> Result<Option<String>, String> {
    let text = std::fs::read_to_string(summary)
        .map_err(|e| format!("cannot read {}: {e}", summary.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: not JSON: {e}", summary.display()))?;
    Ok(v["fault"].as_str().map(str::to_string))
}

/// Runs every job, `parallel` at a time; `progress(index, outcome)` is called as each ends.
/// The outcomes come back in job order.
pub fn run_all(
    bins: &Binaries,
    jobs: &[Job],
    parallel: usize,
    progress: &(dyn Fn(usize, &Outcome) + Sync),
) -> Vec<Outcome> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Outcome>>> = Mutex::new(vec![None; jobs.len()]);
    std::thread::scope(|scope| {
        for _ in 0..parallel.clamp(1, jobs.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(job) = jobs.get(i) else { break };
                    let outcome = run_one(bins, job);
                    progress(i, &outcome);
                    results.lock().unwrap_or_else(|p| p.into_inner())[i] = Some(outcome);
                }
            });
        }
    });
    results
        .into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .into_iter()
        .map(|o| o.unwrap_or_else(|| Outcome::Failed("not run".into())))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instance_names_are_unique_and_in_the_accepted_alphabet() {
        let a = instance_name("d4/rsmc x");
        let b = instance_name("d4/rsmc x");
        assert_ne!(a, b);
        for s in [&a, &b] {
            assert!(s.len() <= 64);
            assert!(
                s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-'),
                "{s}"
            );
        }
        assert!(instance_name(&"x".repeat(200)).len() == 64);
    }

    #[test]
    fn failure_message_prefers_ehads_own_lines() {
        let err = "\u{1b}[2m2026\u{1b}[0m INFO starting\n\
                   ehad: controller `rsmc`: not wired into the daemon yet\n";
        assert_eq!(
            failure_message(err, "exit status: 1"),
            "controller `rsmc`: not wired into the daemon yet"
        );
        let m = failure_message("a\n\nb\nc\nd\n", "exit status: 101");
        assert_eq!(m, "ehad exited with exit status: 101: b | c | d");
        assert!(failure_message("", "signal: 9").contains("printed nothing"));
    }

    #[test]
    fn a_missing_binary_is_a_failed_run_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        let bins = Binaries {
            ehad: dir.path().join("no-ehad"),
            sim: dir.path().join("no-sim"),
        };
        assert!(bins.check().unwrap_err().contains("no-ehad"));
        let job = Job {
            contender: crate::contender::entries(&[])
                .into_iter()
                .find_map(|e| match e {
                    crate::contender::Entry::Run(c) => Some(c),
                    _ => None,
                })
                .unwrap(),
            config: Config::embedded_default(),
            dir: dir.path().join("run"),
        };
        let out = run_all(&bins, &[job.clone(), job], 2, &|_, _| {});
        assert_eq!(out.len(), 2);
        for o in out {
            assert!(
                matches!(&o, Outcome::Failed(m) if m.contains("no-ehad")),
                "{o:?}"
            );
        }
    }
}
