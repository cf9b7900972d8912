//! A run's recording (`run.csv` as ehad writes it), read back as columns.

use std::path::Path;

/// The columns of a run the comparison uses.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    /// Time of each sample since the start of the run [s].
    pub t: Vec<f64>,
    /// Reference position [m].
    pub r: Vec<f64>,
    /// Measured position [m].
    pub y: Vec<f64>,
    /// True position from the simulator [m].
    pub x_true: Vec<f64>,
    /// r - x_true [m].
    pub e: Vec<f64>,
    /// The controller's command before the supervisor's limits (saturation) [V].
    pub u_raw: Vec<f64>,
    /// Command written [V].
    pub u: Vec<f64>,
    /// The command reached the saturation in this sample.
    pub saturated: Vec<bool>,
}

impl Series {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Parses ehad's CSV text; `origin` names it in errors.
    pub fn from_csv_str(text: &str, origin: &str) -> Result<Series, String> {
        let mut reader = csv::Reader::from_reader(text.as_bytes());
        let headers = reader
            .headers()
            .map_err(|e| format!("{origin}: {e}"))?
            .clone();
        let col = |name: &str| {
            headers
                .iter()
                .position(|h| h == name)
                .ok_or_else(|| format!("{origin}: no column `{name}`"))
        };
        let (ct, cr, cy, cx, ce, cur, cu, cs) = (
            col("t")?,
            col("r")?,
            col("y")?,
            col("x_true")?,
            col("e")?,
            col("u_raw")?,
            col("u")?,
            col("saturated")?,
        );
        let mut s = Series::default();
        for (i, row) in reader.records().enumerate() {
            let row = row.map_err(|e| format!("{origin}: {e}"))?;
            let line = i + 2;
            let num = |c: usize| -> Result<f64, String> {
                row[c].parse().map_err(|_| {
                    format!(
                        "{origin} line {line}: `{}` in column {} is not a number",
                        &row[c], &headers[c]
                    )
                })
            };
            s.t.push(num(ct)?);
            s.r.push(num(cr)?);
            s.y.push(num(cy)?);
            s.x_true.push(num(cx)?);
            s.e.push(num(ce)?);
            s.u_raw.push(num(cur)?);
            s.u.push(num(cu)?);
            s.saturated.push(match &row[cs] {
                "true" => true,
                "false" => false,
                other => {
                    return Err(format!(
                        "{origin} line {line}: `{other}` in column saturated is not true/false"
                    ));
                }
            });
        }
        Ok(s)
    }

    /// Reads a `run.csv`; the error names the file and what is wrong.
    pub fn load(path: &Path) -> Result<Series, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        Self::from_csv_str(&text, &path.display().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str =
        "k,t,r,dr,y,sample_seq,x_hat,v_hat,a_hat,x_true,v_true,p1,p2,u_raw,u,e,saturated\n";

    #[test]
    fn reads_ehads_columns_by_name() {
        let text = format!(
            "{HEAD}0,0.0,0.0,0.0,0.0,0,0,0,0,0.0,0,1,1,0,0.5,0.0,false\n\
             1,0.001,1e-6,0.002,2e-7,1,0,0,0,3e-7,0,1,1,12,10,7e-7,true\n"
        );
        let s = Series::from_csv_str(&text, "run.csv").unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s.t, [0.0, 0.001]);
        assert_eq!(s.x_true, [0.0, 3e-7]);
        assert_eq!(s.y[1], 2e-7);
        assert_eq!(s.u_raw, [0.0, 12.0]);
        assert_eq!(s.u, [0.5, 10.0]);
        assert_eq!(s.e[1], 7e-7);
        assert_eq!(s.saturated, [false, true]);
    }

    #[test]
    fn columns_added_at_the_end_are_accepted() {
        let head = HEAD.trim_end().to_string() + ",extra\n";
        let text = format!("{head}0,0.0,0.0,0.0,0.0,0,0,0,0,0.0,0,1,1,-11.5,-10,0.0,true,7\n");
        let s = Series::from_csv_str(&text, "run.csv").unwrap();
        assert_eq!((s.u_raw[0], s.u[0]), (-11.5, -10.0));
    }

    #[test]
    fn bad_rows_name_file_line_and_column() {
        let text = format!("{HEAD}0,0.0,x,0,0,0,0,0,0,0,0,1,1,0,0,0,false\n");
        let e = Series::from_csv_str(&text, "run.csv").unwrap_err();
        assert!(
            e.contains("run.csv line 2") && e.contains("column r"),
            "{e}"
        );
        let e = Series::from_csv_str("k,t\n0,0\n", "run.csv").unwrap_err();
        assert!(e.contains("no column `r`"), "{e}");
    }
}
