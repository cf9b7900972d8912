//! A reference trajectory from a table: r (and optionally dr, d2r) at strictly increasing times,
//! linearly interpolated and held at the ends (zero derivatives outside the table).
//!
//! Missing derivative columns are computed once, at construction, by finite differences of the
//! table at its rows (three-point formulas for uneven spacing, second-order accurate; one-sided
//! three-point at the first and last rows), and then interpolated like given columns:
//! - dr absent: from r;
//! - d2r absent: from dr (given or computed), so that d2r is the derivative of the dr in use.
//!
//! A two-row table has a constant slope and d2r = 0.

use super::{RefSample, ReferenceError};

/// A tabulated reference; [`TableRef::at`] does not allocate (binary search, O(log n)).
#[derive(Debug, Clone, PartialEq)]
pub struct TableRef {
    t: Vec<f64>,
    r: Vec<f64>,
    dr: Vec<f64>,
    d2r: Vec<f64>,
}

const COLUMNS: [&str; 4] = ["t", "r", "dr", "d2r"];

/// Minimum number of data rows.
pub const MIN_ROWS: usize = 2;

impl TableRef {
    /// Parses CSV text: a header naming the columns (`t`, `r` required, `dr`, `d2r` optional,
    /// any order), then one row per sample. Blank lines and lines starting with `#` are
    /// skipped. Errors name the line (1-based, counting every line) and the column.
    pub fn from_csv_str(text: &str) -> Result<Self, ReferenceError> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let (header_line, header) = lines.next().ok_or(ReferenceError::MissingHeader)?;

        // Which known column each field holds.
        let mut layout: Vec<usize> = Vec::new();
        for name in header.split(',').map(str::trim) {
            let Some(col) = COLUMNS.iter().position(|c| *c == name) else {
                return Err(ReferenceError::UnknownColumn {
                    line: header_line,
                    column: name.to_owned(),
                });
            };
            if layout.contains(&col) {
                return Err(ReferenceError::DuplicateColumn {
                    line: header_line,
                    column: COLUMNS[col],
                });
            }
            layout.push(col);
        }
        for required in [0, 1] {
            if !layout.contains(&required) {
                return Err(ReferenceError::MissingColumn {
                    line: header_line,
                    column: COLUMNS[required],
                });
            }
        }

        let mut cols: [Vec<f64>; 4] = Default::default();
        for (line, row) in lines {
            let fields: Vec<&str> = row.split(',').map(str::trim).collect();
            if fields.len() != layout.len() {
                return Err(ReferenceError::FieldCount {
                    line,
                    found: fields.len(),
                    expected: layout.len(),
                });
            }
            for (&col, text) in layout.iter().zip(fields) {
                let column = COLUMNS[col];
                let value: f64 = text.parse().map_err(|_| ReferenceError::Parse {
                    line,
                    column,
                    text: text.to_owned(),
                })?;
                if !value.is_finite() {
                    return Err(ReferenceError::NonFinite {
                        line,
                        column,
                        value,
                    });
                }
                if col == 0
                    && let Some(&previous) = cols[0].last()
                    && value <= previous
                // both finite here
                {
                    return Err(ReferenceError::NonMonotonicTime {
                        line,
                        time: value,
                        previous,
                    });
                }
                cols[col].push(value);
            }
        }
        let rows = cols[0].len();
        if rows < MIN_ROWS {
            return Err(ReferenceError::TooFewRows {
                found: rows,
                needed: MIN_ROWS,
            });
        }
        let [t, r, dr, d2r] = cols;
        let dr = if layout.contains(&2) {
            dr
        } else {
            derivative(&t, &r)
        };
        let d2r = if layout.contains(&3) {
            d2r
        } else {
            derivative(&t, &dr)
        };
        Ok(Self { t, r, dr, d2r })
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Always false: a table has at least two rows.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// First and last time of the table [s].
    pub fn time_span(&self) -> (f64, f64) {
        (self.t[0], self.t[self.t.len() - 1])
    }

    /// Linear interpolation of r, dr, d2r; before the first and after the last row the end
    /// value is held with zero derivatives (also for a NaN time: the first row).
    pub fn at(&self, t: f64) -> RefSample {
        let n = self.t.len();
        if t.is_nan() || t < self.t[0] {
            return RefSample {
                r: self.r[0],
                dr: 0.0,
                d2r: 0.0,
            };
        }
        if t > self.t[n - 1] {
            return RefSample {
                r: self.r[n - 1],
                dr: 0.0,
                d2r: 0.0,
            };
        }
        let i = (self.t.partition_point(|&ti| ti <= t) - 1).min(n - 2);
        let lambda = (t - self.t[i]) / (self.t[i + 1] - self.t[i]);
        let lerp = |y: &[f64]| y[i] + lambda * (y[i + 1] - y[i]);
        RefSample {
            r: lerp(&self.r),
            dr: lerp(&self.dr),
            d2r: lerp(&self.d2r),
        }
    }
}

/// dy/dt at every row: three-point formulas for uneven spacing (central inside, one-sided at the
/// ends); two rows give the constant slope.
fn derivative(t: &[f64], y: &[f64]) -> Vec<f64> {
    let n = t.len();
    if n == 2 {
        let slope = (y[1] - y[0]) / (t[1] - t[0]);
        return vec![slope; 2];
    }
    // Derivative at the middle, left or right point of three (t0, t1, t2).
    let three = |k: usize, at: usize| {
        let (h0, h1) = (t[k + 1] - t[k], t[k + 2] - t[k + 1]);
        let (y0, y1, y2) = (y[k], y[k + 1], y[k + 2]);
        match at {
            0 => {
                -(2.0 * h0 + h1) / (h0 * (h0 + h1)) * y0 + (h0 + h1) / (h0 * h1) * y1
                    - h0 / (h1 * (h0 + h1)) * y2
            }
            1 => {
                -h1 / (h0 * (h0 + h1)) * y0
                    + (h1 - h0) / (h0 * h1) * y1
                    + h0 / (h1 * (h0 + h1)) * y2
            }
            _ => {
                h1 / (h0 * (h0 + h1)) * y0 - (h0 + h1) / (h0 * h1) * y1
                    + (2.0 * h1 + h0) / (h1 * (h0 + h1)) * y2
            }
        }
    };
    (0..n)
        .map(|i| match i {
            0 => three(0, 0),
            i if i == n - 1 => three(n - 3, 2),
            i => three(i - 1, 1),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::TAU;
    use std::fmt::Write;

    fn sine_csv(dt: f64, rows: usize, with_dr: bool) -> String {
        let mut s = String::from(if with_dr { "t,r,dr\n" } else { "t,r\n" });
        for k in 0..rows {
            let t = k as f64 * dt;
            let r = 0.01 * (1.0 - (TAU * t).cos());
            if with_dr {
                writeln!(s, "{t},{r},{}", 0.01 * TAU * (TAU * t).sin()).unwrap();
            } else {
                writeln!(s, "{t},{r}").unwrap();
            }
        }
        s
    }

    #[test]
    fn derivative_formulas_are_exact_for_quadratics_on_uneven_grids() {
        let t = [0.0, 0.1, 0.25, 0.3, 0.7];
        let y: Vec<f64> = t.iter().map(|&t| 3.0 * t * t - 2.0 * t + 1.0).collect();
        let d = derivative(&t, &y);
        for (ti, di) in t.iter().zip(d) {
            assert_relative_eq!(di, 6.0 * ti - 2.0, epsilon = 1e-12);
        }
    }

    #[test]
    fn interpolates_and_holds_the_ends() {
        let tab = TableRef::from_csv_str("t,r,dr,d2r\n0,0,0,1\n1,2,4,1\n3,0,-2,-1\n").unwrap();
        assert_eq!(tab.len(), 3);
        assert_eq!(tab.time_span(), (0.0, 3.0));
        assert_eq!(
            tab.at(0.5),
            RefSample {
                r: 1.0,
                dr: 2.0,
                d2r: 1.0
            }
        );
        assert_eq!(
            tab.at(2.0),
            RefSample {
                r: 1.0,
                dr: 1.0,
                d2r: 0.0
            }
        );
        assert_eq!(
            tab.at(3.0),
            RefSample {
                r: 0.0,
                dr: -2.0,
                d2r: -1.0
            }
        );
        assert_eq!(
            tab.at(-1.0),
            RefSample {
                r: 0.0,
                dr: 0.0,
                d2r: 0.0
            }
        );
        assert_eq!(
            tab.at(f64::NAN),
            RefSample {
                r: 0.0,
                dr: 0.0,
                d2r: 0.0
            }
        );
        assert_eq!(
            tab.at(9.0),
            RefSample {
                r: 0.0,
                dr: 0.0,
                d2r: 0.0
            }
        );
    }

    #[test]
    fn computed_derivatives_match_finite_differences_and_the_source() {
        let dt = 1e-3;
        let tab = TableRef::from_csv_str(&sine_csv(dt, 1001, false)).unwrap();
        let w = TAU;
        for k in [3usize, 100, 250, 517, 990] {
            let t = k as f64 * dt;
            let s = tab.at(t);
            // Central differences of the tabulated r with the table's own spacing.
            let (rp, rm) = (tab.at(t + dt).r, tab.at(t - dt).r);
            assert_relative_eq!(s.dr, (rp - rm) / (2.0 * dt), epsilon = 1e-12);
            // d2r is the derivative of dr; against the second difference of r: O(dt^2).
            assert!(
                (s.d2r - (rp - 2.0 * s.r + rm) / (dt * dt)).abs() < 1e-5,
                "{t}"
            );
            // And both are close to the sampled function's derivatives.
            assert!((s.dr - 0.01 * w * (w * t).sin()).abs() < 1e-6, "{t}");
            assert!((s.d2r - 0.01 * w * w * (w * t).cos()).abs() < 1e-5, "{t}");
        }
        // Between rows, dr is interpolated: still within O(dt^2) of the source.
        let t = 0.3335;
        assert!((tab.at(t).dr - 0.01 * w * (w * t).sin()).abs() < 1e-6);
    }

    #[test]
    fn given_dr_is_used_and_d2r_is_its_derivative() {
        let tab = TableRef::from_csv_str(&sine_csv(1e-3, 501, true)).unwrap();
        let t = 0.2;
        assert_relative_eq!(
            tab.at(t).dr,
            0.01 * TAU * (TAU * t).sin(),
            max_relative = 1e-12
        );
        assert!((tab.at(t).d2r - 0.01 * TAU * TAU * (TAU * t).cos()).abs() < 1e-5);
    }

    #[test]
    fn finite_differences_are_exact_for_a_tabulated_parabola() {
        use super::super::Reference;
        // A parabola tabulated on an uneven grid: the finite differences are exact there.
        let mut csv = String::from("# r = t^2\nt,r\n");
        let times = [0.0, 0.1, 0.15, 0.3, 0.32, 0.5];
        for t in times {
            writeln!(csv, "{t},{}", t * t).unwrap();
        }
        let tab = TableRef::from_csv_str(&csv).unwrap();
        for (i, &t) in times.iter().enumerate() {
            assert_relative_eq!(tab.dr[i], 2.0 * t, epsilon = 1e-12);
            assert_relative_eq!(tab.d2r[i], 2.0, epsilon = 1e-9);
        }
        // Inside a segment r is linear: its central difference is the segment slope, which for
        // a parabola equals the interpolated dr at the segment midpoint.
        let r = Reference::Table(tab);
        let mid = 0.5 * (0.15 + 0.3);
        let s = r.at(mid);
        assert_relative_eq!(s.dr, 2.0 * mid, epsilon = 1e-12);
        assert_relative_eq!(
            s.dr,
            (r.at(mid + 1e-3).r - r.at(mid - 1e-3).r) / 2e-3,
            epsilon = 1e-9
        );
    }

    #[test]
    fn bad_csv_names_line_and_column() {
        let err = |s: &str| TableRef::from_csv_str(s).unwrap_err();
        assert_eq!(err(""), ReferenceError::MissingHeader);
        assert_eq!(err("# only a comment\n"), ReferenceError::MissingHeader);
        assert_eq!(
            err("t,x\n0,0\n1,1\n"),
            ReferenceError::UnknownColumn {
                line: 1,
                column: "x".into()
            }
        );
        assert_eq!(
            err("t,r,t\n"),
            ReferenceError::DuplicateColumn {
                line: 1,
                column: "t"
            }
        );
        assert_eq!(
            err("t,dr\n0,0\n"),
            ReferenceError::MissingColumn {
                line: 1,
                column: "r"
            }
        );
        let e = err("t,r\n0,0\n0.5,0.1\n0.5,0.2\n");
        assert_eq!(
            e,
            ReferenceError::NonMonotonicTime {
                line: 4,
                time: 0.5,
                previous: 0.5
            }
        );
        assert!(
            e.to_string().contains("line 4") && e.to_string().contains("`t`"),
            "{e}"
        );
        let e = err("t,r\n0,0\n\n1,NaN\n");
        assert!(
            matches!(
                e,
                ReferenceError::NonFinite {
                    line: 4,
                    column: "r",
                    ..
                }
            ),
            "{e}"
        );
        let e = err("t,r\n0,0\n1,inf\n");
        assert!(
            matches!(
                e,
                ReferenceError::NonFinite {
                    line: 3,
                    column: "r",
                    ..
                }
            ),
            "{e}"
        );
        let e = err("r,t\n0,0\nabc,1\n");
        assert_eq!(
            e,
            ReferenceError::Parse {
                line: 3,
                column: "r",
                text: "abc".into()
            }
        );
        assert!(
            e.to_string().contains("line 3") && e.to_string().contains("`r`"),
            "{e}"
        );
        assert_eq!(
            err("t,r\n0,0,0\n"),
            ReferenceError::FieldCount {
                line: 2,
                found: 3,
                expected: 2
            }
        );
        assert_eq!(
            err("t,r\n0,0\n"),
            ReferenceError::TooFewRows {
                found: 1,
                needed: 2
            }
        );
        assert_eq!(
            err("t,r\n"),
            ReferenceError::TooFewRows {
                found: 0,
                needed: 2
            }
        );
    }
}
