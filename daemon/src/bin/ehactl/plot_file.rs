//! `ehactl plot FILE`: a recording (or a run CSV) drawn as the thesis-style figure.

use std::path::{Path, PathBuf};

use eha_daemon::recording::{self, Sidecar};

/// The title: the file name, and the controllers that ran when the sidecar names them.
fn title(file: &Path, records: &[eha_daemon::telemetry::TickRecord]) -> String {
    let name = file.file_name().map_or_else(
        || file.display().to_string(),
        |n| n.to_string_lossy().into(),
    );
    let (_, meta) = recording::companion_paths(file);
    let Ok(sidecar) = Sidecar::read(&meta) else {
        return name;
    };
    let mut used: Vec<u8> = records.iter().map(|r| r.controller).collect();
    used.dedup();
    let mut names: Vec<&str> = Vec::new();
    for id in used {
        if let Some(n) = sidecar.meta.controllers.get(usize::from(id))
            && names.last() != Some(&n.as_str())
        {
            names.push(n);
        }
    }
    if names.is_empty() {
        name
    } else {
        format!("{name}: {}", names.join(" -> "))
    }
}

pub fn plot(file: &Path, out: Option<&Path>, heading: Option<&str>) -> Result<(), String> {
    let got = recording::read_csv_tolerant(file).map_err(|e| e.to_string())?;
    // A crash while recording leaves a cut last row: plot the whole ones, and say so.
    if let Some(why) = &got.truncated {
        eprintln!("ehactl: warning: {why}");
    }
    let mut records = got.records;
    let Some(first) = records.first().copied() else {
        return Err(format!("{}: no records to plot", file.display()));
    };
    let out: PathBuf = out.map_or_else(|| file.with_extension("svg"), Path::to_path_buf);
    let mut heading = heading.map_or_else(|| title(file, &records), str::to_string);
    // A recording starts anywhere in the service's life: its time axis starts at 0.
    if first.t != 0.0 {
        for r in &mut records {
            r.t -= first.t;
        }
        heading.push_str(&format!(" (t = 0 at tick {}, {:.3} s)", first.k, first.t));
    }
    eha_daemon::plot::draw(&out, &records, &heading).map_err(|e| e.to_string())?;
    println!(
        "wrote {} ({} records, {:.3} s)",
        out.display(),
        records.len(),
        records.last().map_or(0.0, |r| r.t)
    );
    Ok(())
}
