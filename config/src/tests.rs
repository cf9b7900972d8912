use super::*;
use eha_control::EhaParams;

fn with(edit: impl FnOnce(&mut toml::Table)) -> Result<Config, ConfigError> {
    let mut table: toml::Table = toml::from_str(EMBEDDED_SIM).unwrap();
    edit(&mut table);
    Config::from_toml_str(&toml::to_string(&table).unwrap(), "test.toml")
}

fn section<'a>(t: &'a mut toml::Table, name: &str) -> &'a mut toml::Table {
    t.get_mut(name).unwrap().as_table_mut().unwrap()
}

#[test]
fn embedded_default_is_valid_and_is_the_thesis_rig() {
    let c = Config::embedded_default();
    assert_eq!(c.eha_params(), EhaParams::THESIS);
    assert_eq!(c.period(), 0.001);
    assert_eq!(c.controller.kind, ControllerKind::HinfPiFf);
    assert_eq!(c.reference, ReferenceConfig::D4 { scale: 0.2 });
}

#[test]
fn round_trips_through_toml() {
    let c = Config::embedded_default();
    let again = Config::from_toml_str(&c.to_toml_string(), "round trip").unwrap();
    assert_eq!(c, again);
}

#[test]
fn malformed_toml_names_the_origin_and_line() {
    let e = Config::from_toml_str("schema = 1\n[plant\nmass = 3", "broken.toml").unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, ConfigError::Parse { .. }), "{msg}");
    assert!(msg.starts_with("broken.toml:"), "{msg}");
    assert!(msg.contains("line 2"), "{msg}");
}

#[test]
fn unknown_controller_lists_the_accepted_names() {
    let e = with(|t| {
        section(t, "controller").insert("kind".into(), "fuzzy".into());
    })
    .unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("fuzzy") && msg.contains("hinf_pi_ff") && msg.contains("pid"),
        "{msg}"
    );
    let e = ControllerKind::from_name("fuzzy").unwrap_err();
    assert_eq!(e.field(), Some("controller"));
    assert!(e.to_string().contains("one of hinf_pi_ff, pid"), "{e}");
}

#[test]
fn unknown_keys_are_refused() {
    let e = with(|t| {
        section(t, "plant").insert("mas".into(), 20.0.into());
    })
    .unwrap_err();
    assert!(e.to_string().contains("mas"), "{e}");
}

/// Sets `path` (dot-separated table keys, then the key) in the shipped file to `value`.
fn set(path: &str, value: toml::Value) -> Result<Config, ConfigError> {
    with(|t| {
        let mut keys: Vec<&str> = path.split('.').collect();
        let last = keys.pop().unwrap();
        let mut table = t;
        for k in keys {
            table = section(table, k);
        }
        table.insert(last.into(), value);
    })
}

#[test]
fn bad_values_name_field_value_and_range() {
    let cases: [(&str, toml::Value, &str); 9] = [
        ("plant.mass", (-1.0).into(), "-1"),
        ("plant.printed_a32", 3.0.into(), "3"),
        ("sensor.resolution", 0.0.into(), "0"),
        ("loop.rate_hz", 1e9.into(), "1000000000"),
        ("loop.priority", 0.into(), "0"),
        ("actuator.max_volts", 0.0.into(), "0"),
        ("reference.scale", 5.0.into(), "5"),
        ("run.duration", (-2.0).into(), "-2"),
        ("backend.sim.instance", "a/b".into(), "\"a/b\""),
    ];
    for (field, v, shown) in cases {
        let e = set(field, v).unwrap_err();
        assert_eq!(e.field(), Some(field), "{e}");
        let msg = e.to_string();
        assert!(msg.starts_with("test.toml: "), "{msg}");
        assert!(
            msg.contains(&format!("`{field}` = {shown}: expected")),
            "{msg}"
        );
    }
}

#[test]
fn nan_is_refused_even_where_serde_accepts_it() {
    let e = with(|t| {
        section(t, "plant").insert("bulk_modulus".into(), f64::NAN.into());
    })
    .unwrap_err();
    assert_eq!(e.field(), Some("plant.bulk_modulus"), "{e}");
}

#[test]
fn measurement_variance_defaults_to_quantisation() {
    let c = Config::embedded_default();
    assert!((c.measurement_variance() - 1e-14 / 12.0).abs() < 1e-20);
}

#[test]
fn control_file_settings_are_checked_and_default_when_left_out() {
    let cases: [(&str, toml::Value, &str); 6] = [
        ("control.max_file_bytes", 0.into(), "0"),
        ("control.file_timeout_ms", 0.into(), "0"),
        ("control.idle_timeout_s", 0.into(), "0"),
        ("control.service_user", "".into(), "\"\""),
        (
            "control.gains_dirs",
            toml::Value::Array(vec!["gains".into()]),
            "\"gains\"",
        ),
        (
            "control.reference_dirs",
            toml::Value::Array(vec!["/srv/../etc".into()]),
            "\"/srv/../etc\"",
        ),
    ];
    for (field, v, shown) in cases {
        let e = set(field, v).unwrap_err();
        let msg = e.to_string();
        assert!(e.field().is_some_and(|f| f.starts_with(field)), "{msg}");
        assert!(msg.contains(&format!("= {shown}: expected")), "{msg}");
    }
    // A [control] table with only the socket takes the defaults for the rest.
    let c = with(|t| {
        let control = section(t, "control");
        control.retain(|k, _| k == "socket");
    })
    .unwrap();
    assert_eq!(c.control.gains_dirs, ControlConfig::default().gains_dirs);
    assert_eq!(c.control.max_file_bytes, 16 << 20);
}

#[test]
fn every_sine_frequency_the_rig_cannot_follow_is_refused() {
    let sine = |amplitude: f64, freq: f64| {
        with(|t| {
            let r = section(t, "reference");
            r.clear();
            r.insert("kind".into(), "sine".into());
            r.insert("amplitude".into(), amplitude.into());
            r.insert("freq_hz".into(), freq.into());
        })
    };
    sine(0.005, 1.0).unwrap();
    // 1e308 Hz (a NaN reference before), 499.9 Hz (+/-10 V before), Nyquist itself.
    for f in [1e308, 499.9, 500.0, f64::INFINITY, 0.0, -1.0] {
        let e = sine(0.001, f).unwrap_err();
        assert_eq!(e.field(), Some("reference.freq_hz"), "{e}");
        assert!(e.to_string().contains("below Nyquist (500 Hz)"), "{e}");
    }
    // 1 mm at 30 Hz is 0.19 m/s peak: faster than the piston (0.137 m/s).
    let e = sine(0.001, 30.0).unwrap_err();
    assert!(e.to_string().contains("m/s"), "{e}");
}
