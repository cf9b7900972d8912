//! Recording names: an operator names a recording, the service puts it in its recording
//! directory. A name is one plain file name, so no request can reach a file elsewhere
//! (no `/`, no `..`, no hidden names, nothing a shell or a reader would treat specially).

/// Longest name accepted [bytes].
pub const MAX_NAME_LEN: usize = 128;

/// What a name may be, for error messages.
pub const NAME_RULE: &str = "a recording name: 1 to 128 of the letters, digits, `-`, `_` and \
    `.`, not starting with `.` (no `/`: the file goes into `[recording] dir`), optionally ending \
    in `.csv`";

/// The CSV file name of the recording `name` (`.csv` appended unless it is there), or why the
/// name is refused.
pub fn csv_file_name(name: &str) -> Result<String, &'static str> {
    if name.is_empty() || name.len() > MAX_NAME_LEN {
        return Err(NAME_RULE);
    }
    if name.starts_with('.') {
        return Err(NAME_RULE);
    }
    let plain = |c: char| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.');
    if !name.chars().all(plain) {
        return Err(NAME_RULE);
    }
    let stem = name.strip_suffix(".csv").unwrap_or(name);
    if stem.is_empty() {
        return Err(NAME_RULE);
    }
    Ok(format!("{stem}.csv"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_names_get_csv_appended_once() {
        assert_eq!(csv_file_name("run-1").unwrap(), "run-1.csv");
        assert_eq!(csv_file_name("run_1.csv").unwrap(), "run_1.csv");
        assert_eq!(csv_file_name("a.b").unwrap(), "a.b.csv");
    }

    #[test]
    fn paths_and_odd_names_are_refused() {
        for bad in [
            "",
            ".",
            "..",
            "../x",
            "a/b",
            "/etc/passwd",
            ".hidden",
            ".csv",
            "x\0y",
            "sp ace",
            "semi;colon",
            "tab\t",
            "é",
            &"a".repeat(MAX_NAME_LEN + 1),
        ] {
            assert!(csv_file_name(bad).is_err(), "{bad:?} accepted");
        }
    }
}
