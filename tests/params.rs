//! The parameter file: the built-in arm loads, and every kind of bad value is
//! an error that names the file and the field.

use std::path::Path;

use armbond::arm::params::{ArmParams, BUILTIN_TOML, ParamError};

fn load_modified(from: &str, to: &str) -> Result<ArmParams, ParamError> {
    assert!(
        BUILTIN_TOML.contains(from),
        "test fixture out of date: {from}"
    );
    ArmParams::from_toml_str(
        &BUILTIN_TOML.replacen(from, to, 1),
        Path::new("edited.toml"),
    )
}

fn field_error(from: &str, to: &str) -> (String, String) {
    match load_modified(from, to) {
        Err(ParamError::Field {
            path,
            field,
            message,
        }) => {
            assert_eq!(path, Path::new("edited.toml"));
            (field, message)
        }
        other => panic!("expected a field error, got {other:?}"),
    }
}

#[test]
fn builtin_file_loads_with_paper_values_in_si() {
    let p = ArmParams::builtin();
    assert_eq!(p.rod5.mass, 0.73);
    assert_eq!(p.rod6.length, 0.2);
    assert_eq!(p.motor.torque_constant, 0.39);
    assert_eq!(p.end_effector.mass, 1.05);
    assert_eq!(p.citrus.mass, 0.285);
    // Degrees in the file become radians.
    assert!((p.joint5.stroke - std::f64::consts::PI).abs() < 1e-15);
    assert!((p.joint6.stroke - 2.0 * std::f64::consts::PI).abs() < 1e-15);
}

#[test]
fn rod6_printed_inertia_is_flagged_as_implausible() {
    let p = ArmParams::builtin();
    let rod6: Vec<_> = p
        .warnings
        .iter()
        .filter(|w| w.contains("rod6.inertia"))
        .collect();
    assert_eq!(rod6.len(), 1, "warnings: {:#?}", p.warnings);
    assert!(rod6[0].contains("radius of gyration"));
    assert!(
        rod6[0].contains("ixx = 1.252e-1") && rod6[0].contains("iyy = 1.194e-1"),
        "{}",
        rod6[0]
    );
    // Rod 5's Table 2 Izz (k = 0.091 m on a 0.06 m link) is flagged too.
    assert!(
        p.warnings
            .iter()
            .any(|w| w.contains("rod5.inertia") && w.contains("izz")),
        "{:#?}",
        p.warnings
    );
}

#[test]
fn negative_mass_names_the_field() {
    let (field, msg) = field_error(
        r#"mass = { value = 0.73, unit = "kg""#,
        r#"mass = { value = -0.73, unit = "kg""#,
    );
    assert_eq!(field, "rod5.mass");
    assert!(msg.contains("positive"), "{msg}");
}

#[test]
fn zero_inductance_and_resistance_are_rejected() {
    let (field, _) = field_error("value = 5.4e-3, unit = \"H\"", "value = 0.0, unit = \"H\"");
    assert_eq!(field, "motor.inductance");
    let (field, _) = field_error("value = 2.3, unit = \"ohm\"", "value = 0.0, unit = \"ohm\"");
    assert_eq!(field, "motor.resistance");
}

#[test]
fn wrong_unit_is_an_error_not_a_silent_factor() {
    let (field, msg) = field_error(
        r#"mass = { value = 0.73, unit = "kg""#,
        r#"mass = { value = 730, unit = "g""#,
    );
    assert_eq!(field, "rod5.mass");
    assert!(msg.contains("\"kg\"") && msg.contains("\"g\""), "{msg}");
}

#[test]
fn nan_is_rejected() {
    let (field, msg) = field_error("value = 2.3, unit = \"ohm\"", "value = nan, unit = \"ohm\"");
    assert_eq!(field, "motor.resistance");
    assert!(msg.contains("finite"), "{msg}");
}

#[test]
fn inertia_breaking_the_triangle_inequality_is_rejected() {
    let (field, msg) = field_error(
        r#"izz = { value = 6.6e-3, unit = "kg m^2""#,
        r#"izz = { value = 0.3, unit = "kg m^2""#,
    );
    assert_eq!(field, "rod6.izz");
    assert!(msg.contains("triangle"), "{msg}");
}

#[test]
fn zero_and_negative_timestep_are_rejected() {
    for v in ["0.0", "-1e-3"] {
        let (field, _) = field_error(
            r#"timestep = { value = 1.0e-4"#,
            &format!("timestep = {{ value = {v}"),
        );
        assert_eq!(field, "simulation.timestep");
    }
}

#[test]
fn empty_source_is_rejected() {
    let (field, msg) = field_error(r#"source = "Table 3, Re""#, r#"source = """#);
    assert_eq!(field, "motor.resistance");
    assert!(msg.contains("source"), "{msg}");
}

#[test]
fn unknown_and_missing_fields_are_syntax_errors_with_a_position() {
    match load_modified("[rod5]\n", "[rod5]\ndensity = 3\n") {
        Err(ParamError::Syntax { message, .. }) => {
            assert!(
                message.contains("density") && message.contains("line"),
                "{message}"
            )
        }
        other => panic!("expected a syntax error, got {other:?}"),
    }
    let without = BUILTIN_TOML.replace("[citrus]", "[citrus_renamed]");
    match ArmParams::from_toml_str(&without, Path::new("x.toml")) {
        Err(ParamError::Syntax { message, .. }) => assert!(message.contains("citrus"), "{message}"),
        other => panic!("expected a syntax error, got {other:?}"),
    }
}

#[test]
fn missing_file_names_the_path() {
    let err = ArmParams::load(Path::new("/nonexistent/arm.toml")).unwrap_err();
    assert!(err.to_string().contains("/nonexistent/arm.toml"), "{err}");
}

#[test]
fn the_parameter_file_in_the_working_directory_is_what_commands_read_by_default() {
    // Editing urdf/picking_arm.toml changed nothing: the commands read a copy
    // compiled into the binary.
    let base = std::env::temp_dir().join(format!("armbond-default-params-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let (edited, bare) = (base.join("edited"), base.join("bare"));
    std::fs::create_dir_all(edited.join("urdf")).unwrap();
    std::fs::create_dir_all(&bare).unwrap();
    let heavier = BUILTIN_TOML.replacen("mass = { value = 1.05,", "mass = { value = 1.5,", 1);
    assert_ne!(
        heavier, BUILTIN_TOML,
        "the end-effector mass line is in the file"
    );
    std::fs::write(edited.join("urdf/picking_arm.toml"), heavier).unwrap();
    let run = |dir: &Path| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_armbond"))
            .args(["urdf", "--out-dir", "out"])
            .current_dir(dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let urdf = std::fs::read_to_string(dir.join("out/picking_arm_unload.urdf")).unwrap();
        (urdf, String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let (urdf, stderr) = run(&edited);
    assert!(urdf.contains(r#"<mass value="1.5"/>"#), "{urdf}");
    assert!(
        !stderr.contains("urdf/picking_arm.toml is not in the working directory"),
        "{stderr}"
    );
    // Without the file: the built-in copy, said so once.
    let (urdf, stderr) = run(&bare);
    assert!(urdf.contains(r#"<mass value="1.05"/>"#), "{urdf}");
    assert_eq!(
        stderr
            .matches("urdf/picking_arm.toml is not in the working directory")
            .count(),
        1,
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&base);
}
