//! The paper's Table 5, recomputed from the measured averages of its
//! Section 3.5.

mod common;

use armbond::arm::paper::{TABLE5_PEA, TABLE5_TEA, table5, tea};

#[test]
fn table5_reproduces_where_the_papers_arithmetic_does() {
    let t = table5();
    assert_eq!(t.len(), 12);
    let failing: Vec<String> = t
        .iter()
        .filter(|e| !e.reproduces)
        .map(|e| format!("{} {} {}", e.mode, e.joint, e.quantity))
        .collect();
    // Nine of twelve reproduce exactly at the printed precision from the
    // printed averages. In harvest mode the paper's text subtracts unrounded
    // means (rotational powers 10.5344 and 5.4326 W, where the printed
    // averages give 10.535 and 5.433 W): joint V's Pea comes out 9.4815 W
    // (printed 9.481) and joint VI's 4.8897 W (printed 4.8893); joint VI's Tea,
    // 9.33788 N m by Eq. 32 even on the printed Pea, is printed truncated
    // (9.337) where every other entry is rounded.
    assert_eq!(
        failing,
        ["harvest V Pea", "harvest VI Pea", "harvest VI Tea"],
        "{t:#?}"
    );
    for e in t.iter().filter(|e| !e.reproduces) {
        assert!(!e.note.is_empty());
    }
    // Eq. 32 on the printed Pea reproduces every printed Tea but harvest VI.
    for m in 0..3 {
        for k in 0..2 {
            let d = [[3, 3], [3, 2], [2, 3]][m][k];
            let f = 10f64.powi(d);
            let r = (tea(TABLE5_PEA[m][k], [12.5, 5.0][k]) * f).round() / f;
            assert_eq!(
                r == TABLE5_TEA[m][k],
                !(m == 2 && k == 1),
                "mode {m} joint {k}: {r}"
            );
        }
    }
}

#[test]
fn table6_columns_come_from_both_engines_and_eq33() {
    use armbond::arm::motions::Motion;
    use armbond::arm::params::{ArmParams, LoadMode};
    use armbond::arm::report::{run_both, table6};
    let p = ArmParams::builtin();
    let runs = vec![
        run_both(
            &armbond::arm::scenario(&p, &p, LoadMode::Harvest, &Default::default()).unwrap(),
            &p,
            LoadMode::Harvest,
            Motion::V,
            &Default::default(),
        )
        .unwrap(),
    ];
    let rows = table6(&p, &runs);
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert_eq!((r.mode.as_str(), r.joint.as_str()), ("harvest", "V"));
    assert!(
        (r.torque_bondgraph - r.torque_mujoco).abs() < 1e-9
            && (r.power_bondgraph - r.power_mujoco).abs() < 1e-9
    );
    assert!(
        ((r.error_power - (r.power_bondgraph - 9.481) / 9.481 * 100.0) / r.error_power).abs()
            < 1e-12
    );
    // Joint V lifts the arm: mean torque and power are positive, and the
    // electrical power covers the mechanical power plus copper loss.
    assert!(
        r.torque_bondgraph > 0.0
            && r.power_bondgraph > 0.0
            && r.electrical_power > r.power_bondgraph
    );
}

#[test]
fn identification_fits_two_modes_and_reports_the_third() {
    use armbond::arm::identify::{identify, write_into};
    use armbond::arm::params::{ArmParams, BUILTIN_TOML};
    let p = ArmParams::builtin();
    let id = identify(&p, [0, 1], &Default::default()).unwrap();
    assert_eq!(id.tested_on, "harvest");
    // The fitted modes are reproduced to about a per cent (the friction's
    // effect on tracking is not in the linear estimate).
    for (mode, joint, meas, model) in &id.residuals {
        assert!(
            ((model - meas) / meas).abs() < 0.02,
            "{mode} {joint}: {model} vs {meas}"
        );
    }
    let (lo, hi) = id.range;
    assert!(lo.b5 <= id.fit.b5 && id.fit.b5 <= hi.b5 && lo.b6 <= id.fit.b6 && id.fit.b6 <= hi.b6);
    assert!(id.held_out.iter().all(|h| h.3.is_finite()));
    // The fitted values go into a parameter file that loads, with sources.
    let text = write_into(BUILTIN_TOML, &id.fit, &id.fitted_on).unwrap();
    let q = ArmParams::from_toml_str(&text, std::path::Path::new("identified.toml")).unwrap();
    assert_eq!(q.joint5.damping, id.fit.b5);
    assert!((q.joint5.start - id.fit.start5).abs() < 1e-12);
    assert!(text.contains("fitted by armbond identify"));
}

#[test]
fn sweep_energy_and_peak_torque_grow_with_the_end_effector_mass() {
    use armbond::arm::params::ArmParams;
    use armbond::arm::sweep::{CSV_HEADER, axes, point, to_csv};
    let p = ArmParams::builtin();
    let ax = &axes()[0];
    assert_eq!(ax.name, "end_effector.mass");
    let light = point(&p, ax, 0.5, &Default::default()).unwrap();
    let heavy = point(&p, ax, 2.0, &Default::default()).unwrap();
    assert!(heavy.energy[0] + heavy.energy[1] > light.energy[0] + light.energy[1]);
    assert!(
        heavy.peak_torque[0] > light.peak_torque[0]
            && heavy.peak_current[1] > light.peak_current[1]
    );
    let csv = to_csv(&[light, heavy]);
    assert!(csv.starts_with(CSV_HEADER) && csv.lines().count() == 3);
}

#[test]
fn identify_without_params_writes_the_fit_into_the_working_file_it_read_keeping_its_edits() {
    // Run where urdf/picking_arm.toml exists and differs from the built-in
    // copy, `identify` fitted on the working file but wrote the fitted
    // values into the built-in copy's text: the user's edits were dropped
    // from the fitted file.
    let dir = common::temp_dir("identify-working-file");
    std::fs::create_dir_all(dir.join("urdf")).unwrap();
    let builtin = armbond::arm::params::BUILTIN_TOML;
    let edited = common::set_value(
        &format!("# a note of the user's own\n{builtin}"),
        "mass",
        "[citrus]",
        "0.3",
    );
    assert_ne!(edited, builtin);
    std::fs::write(dir.join("urdf/picking_arm.toml"), &edited).unwrap();
    let out = common::armbond(&["identify", "--quiet"], &dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fitted = std::fs::read_to_string(dir.join("results/identified.toml")).unwrap();
    assert!(
        fitted.starts_with("# a note of the user's own\n"),
        "{fitted}"
    );
    let p = armbond::arm::params::ArmParams::from_toml_str(
        &fitted,
        std::path::Path::new("identified.toml"),
    )
    .unwrap();
    assert_eq!(p.citrus.mass, 0.3);
}
