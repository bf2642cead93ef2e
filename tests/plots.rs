//! Plot details a reader meets: readable ticks.

use armbond::harness::plot::tick;

#[test]
fn ticks_are_plain_decimals_in_the_everyday_range_and_scientific_outside() {
    // They read `3.000e0` and `-5.000e-1`.
    assert_eq!(tick(3.0), "3");
    assert_eq!(tick(-0.5), "-0.5");
    assert_eq!(tick(1.25), "1.25");
    assert_eq!(tick(2500.0), "2500");
    assert_eq!(tick(0.001), "0.001");
    assert_eq!(tick(0.0), "0");
    assert_eq!(tick(-0.0), "0");
    assert_eq!(tick(6e-12), "6.00e-12");
    assert_eq!(tick(1.5e5), "1.50e5");
    // At most 4 significant digits.
    assert_eq!(tick(1.23456), "1.235");
}

/// The pixels of a PNG as RGB rows.
fn pixels(path: &std::path::Path) -> (usize, Vec<[u8; 3]>) {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    let px = buf[..info.buffer_size()]
        .chunks(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    (info.width as usize, px)
}

#[test]
fn difference_panels_draw_the_tolerance_band_above_a_round_off_difference() {
    use armbond::harness::engine::{JointState, Sample};
    use armbond::harness::plot::{Band, case_plot};
    let run = |offset: f64| -> Vec<Sample> {
        (0..=200)
            .map(|k| {
                let t = k as f64 * 0.01;
                Sample::new(
                    JointState {
                        t,
                        q: vec![t],
                        qd: vec![1.0],
                        i: vec![0.0],
                    },
                    vec![0.0],
                    &[0.0],
                    vec![t.sin() + offset],
                )
            })
            .collect()
    };
    let dir = std::env::temp_dir().join(format!("armbond-plot-band-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("case.png");
    let band = Band {
        abs: 1e-7,
        rel: 1e-9,
    };
    case_plot(
        &path,
        "case",
        &["j".into()],
        &run(0.0),
        &run(1e-12),
        [band, band],
    )
    .unwrap();
    let (w, px) = pixels(&path);
    let rows = px.len() / w;
    // Four panels of 300 px under a 60 px caption; the torque difference is
    // the second. Its grey band (120 grey at 45 % over white) and the
    // joint's blue line (40, 120, 230).
    let (top, bottom) = (60 + 300, 60 + 600);
    assert!(rows >= bottom);
    // Rows where a colour runs along most of the time axis (both are
    // constant here), which no grid line or legend swatch does.
    let rows_of = |want: &dyn Fn([u8; 3]) -> bool| -> Vec<usize> {
        (top..bottom)
            .filter(|&r| (0..w).filter(|&c| want(px[r * w + c])).count() > w / 2)
            .collect()
    };
    let grey = rows_of(&|p| p.iter().all(|&v| (193..=195).contains(&v)));
    let blue = rows_of(&|p| p == [40, 120, 230]);
    assert!(
        !grey.is_empty() && !blue.is_empty(),
        "grey {grey:?} blue {blue:?}"
    );
    // The band (1e-7 N m) sits five decades above the difference (1e-12).
    let (g, b) = (
        grey.iter().sum::<usize>() / grey.len(),
        blue.iter().sum::<usize>() / blue.len(),
    );
    assert!(g + 100 < b, "band at row {g}, difference at row {b}");
}
