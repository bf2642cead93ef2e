//! Fuzz target `trajectory`: see [`armbond_fuzz::trajectory`].
//!
//! Built by `cargo afl build` (which sets `cfg(fuzzing)`) it is an AFL++
//! persistent-mode target; built plainly it replays the files and
//! directories named on its command line (the corpus, saved crashes).

#[cfg(fuzzing)]
fn main() {
    afl::fuzz!(|data: &[u8]| armbond_fuzz::trajectory(data));
}

#[cfg(not(fuzzing))]
fn main() -> std::process::ExitCode {
    armbond_fuzz::replay("trajectory", armbond_fuzz::trajectory)
}
