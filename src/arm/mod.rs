//! The arm of the paper: its parameter file, URDF generation and the URDF to
//! MJCF conversion with DC-motor actuators.

pub mod bondgraph;
pub mod kinematics;
pub mod mjcf;
pub mod paper;
pub mod params;
pub mod urdf;

use std::path::Path;

use params::{ArmParams, LoadMode};

/// File name of the MJCF for a mode, e.g. `picking_arm_harvest.xml`.
pub fn mjcf_file_name(params: &ArmParams, mode: LoadMode) -> String {
    format!("{}_{}.xml", params.name, mode.name())
}

/// The MJCF of the arm in a mode, made the way `armbond urdf` then
/// `armbond mjcf` make it: parameters to URDF text, urdf-rs, converter.
pub fn mjcf_for_mode(params: &ArmParams, mode: LoadMode) -> Result<String, mjcf::MjcfError> {
    let urdf_text = urdf::generate(params, mode);
    let name = urdf::file_name(params, mode);
    let options = mjcf::MjcfOptions::for_arm(params, &format!("{}_{}", params.name, mode.name()));
    mjcf::convert_str(&urdf_text, Path::new(&name), &options)
}
