//! The paper's results beside ours: Table 5 recomputed from the measured
//! averages of Section 3.5, Table 6 with our model's columns, the energy of
//! one 12 s cycle, and the sensitivity of our numbers to the assumed values.

use serde::Serialize;

use super::params::{ArmParams, LoadMode};

/// The measured averages of Section 3.5, W.
pub struct Measured {
    /// Standby power per mode (one value for the two joints' system).
    pub standby: [f64; 3],
    /// Working power per mode and joint (V, VI).
    pub working: [[f64; 2]; 3],
}

/// Section 3.5's overall averages: standby 5.305, 5.362, 5.373 W; working
/// power of joint V 15.453, 15.706, 15.908 W and of joint VI 10.459, 10.621,
/// 10.806 W (idle, unload, harvest).
pub const MEASURED: Measured = Measured {
    standby: [5.305, 5.362, 5.373],
    working: [[15.453, 10.459], [15.706, 10.621], [15.908, 10.806]],
};

/// Motor efficiency assumed by the paper (Section 3.5).
pub const EFFICIENCY: f64 = 0.9;

/// The speeds Eq. 32 uses, r/min: joint V 12.5 ("after reduction by the
/// gearbox, the motor speed was 12.5 r/min"), joint VI 5.
pub const NE_RPM: [f64; 2] = [12.5, 5.0];

/// Table 5 as printed: Pea (W) and Tea (N m) per mode (rows) and joint (columns).
pub const TABLE5_PEA: [[f64; 2]; 3] = [[9.1332, 4.6386], [9.3096, 4.7331], [9.481, 4.8893]];
/// Table 5's Tea as printed.
pub const TABLE5_TEA: [[f64; 2]; 3] = [[6.977, 8.859], [7.112, 9.04], [7.24, 9.337]];
/// Decimal places printed for each Table 5 Pea.
pub const TABLE5_PEA_DECIMALS: [[i32; 2]; 3] = [[4, 4], [4, 4], [3, 4]];
/// Decimal places printed for each Table 5 Tea.
pub const TABLE5_TEA_DECIMALS: [[i32; 2]; 3] = [[3, 3], [3, 2], [2, 3]];
/// The rotational powers the paper's text gives (Section 3.5), W.
pub const PAPER_ROTATIONAL: [[f64; 2]; 3] = [[10.148, 5.154], [10.344, 5.259], [10.5344, 5.4326]];

/// Table 6 as printed: Tmodel, Tmeasured (N m), Pmodel, Pmeasured (W) per mode and joint.
pub const TABLE6: [[[f64; 4]; 2]; 3] = [
    [[6.903, 6.977, 9.03, 9.133], [8.83, 8.859, 4.623, 4.639]],
    [[7.032, 7.112, 9.223, 9.31], [8.957, 9.04, 4.675, 4.733]],
    [[7.103, 7.24, 9.291, 9.481], [9.14, 9.337, 4.781, 4.889]],
];

/// One recomputed Table 5 entry.
#[derive(Debug, Clone, Serialize)]
pub struct Table5Entry {
    /// Load mode.
    pub mode: String,
    /// "V" or "VI".
    pub joint: String,
    /// "Pea" (W) or "Tea" (N m).
    pub quantity: String,
    /// As printed.
    pub printed: f64,
    /// Recomputed from the measured averages.
    pub recomputed: f64,
    /// Recomputed, rounded to the printed decimals.
    pub recomputed_rounded: f64,
    /// Whether it equals the printed value at the printed precision.
    pub reproduces: bool,
    /// What the difference comes from, where it does not reproduce.
    pub note: String,
}

fn round_to(x: f64, decimals: i32) -> f64 {
    let f = 10f64.powi(decimals);
    (x * f).round() / f
}

/// `Tea = 60 Pea / (2 pi ne)` (Eq. 32), N m.
pub fn tea(pea: f64, ne_rpm: f64) -> f64 {
    60.0 * pea / (2.0 * std::f64::consts::PI * ne_rpm)
}

/// Table 5 recomputed from Section 3.5's averages: rotational power =
/// working - standby, Pea = 0.9 x rotational, Tea by Eq. 32.
pub fn table5() -> Vec<Table5Entry> {
    let mut out = Vec::new();
    for (m, mode) in LoadMode::ALL.iter().enumerate() {
        for (k, joint) in ["V", "VI"].iter().enumerate() {
            let rot = MEASURED.working[m][k] - MEASURED.standby[m];
            let pea = EFFICIENCY * rot;
            let pd = TABLE5_PEA_DECIMALS[m][k];
            let pea_r = round_to(pea, pd);
            let pea_ok = (pea_r - TABLE5_PEA[m][k]).abs() < 0.5 * 10f64.powi(-pd);
            let paper_rot = PAPER_ROTATIONAL[m][k];
            let pea_note = if pea_ok {
                String::new()
            } else {
                format!(
                    "working - standby = {:.4} W from the printed averages, but the paper's text uses {paper_rot} W \
                     (0.9 x {paper_rot} = {:.5} W): it subtracted unrounded means",
                    rot,
                    EFFICIENCY * paper_rot
                )
            };
            out.push(Table5Entry {
                mode: mode.name().into(),
                joint: (*joint).into(),
                quantity: "Pea".into(),
                printed: TABLE5_PEA[m][k],
                recomputed: pea,
                recomputed_rounded: pea_r,
                reproduces: pea_ok,
                note: pea_note,
            });
            // Tea from our Pea, and what the printed Pea gives.
            let td = TABLE5_TEA_DECIMALS[m][k];
            let t = tea(pea, NE_RPM[k]);
            let t_r = round_to(t, td);
            let t_ok = (t_r - TABLE5_TEA[m][k]).abs() < 0.5 * 10f64.powi(-td);
            let from_printed = tea(TABLE5_PEA[m][k], NE_RPM[k]);
            let note = if t_ok {
                String::new()
            } else {
                let trunc = (from_printed * 10f64.powi(td)).floor() / 10f64.powi(td);
                format!(
                    "Eq. 32 on the printed Pea gives {from_printed:.5} N m, which rounds to {:.*} ; the printed {} is it truncated ({trunc:.*}), \
                     while the other entries are rounded",
                    td as usize,
                    round_to(from_printed, td),
                    TABLE5_TEA[m][k],
                    td as usize
                )
            };
            out.push(Table5Entry {
                mode: mode.name().into(),
                joint: (*joint).into(),
                quantity: "Tea".into(),
                printed: TABLE5_TEA[m][k],
                recomputed: t,
                recomputed_rounded: t_r,
                reproduces: t_ok,
                note,
            });
        }
    }
    out
}

/// Eq. 33: relative error of a model value against a measured one, %.
pub fn relative_error(model: f64, measured: f64) -> f64 {
    (model - measured) / measured * 100.0
}

/// The steady part of a motion: the constant-speed phase, less one second
/// after the start-up ramp for the electrical and control transients to settle.
pub fn steady_window(p: &ArmParams) -> (f64, f64) {
    (p.motion.ramp + 1.0, p.motion.duration - p.motion.ramp)
}
