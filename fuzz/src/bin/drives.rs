//! Fuzz target `drives`: see [`armbond_fuzz::drives`].
//!
//! Built by `cargo afl build` (which sets `cfg(fuzzing)`) it is an AFL++
//! persistent-mode target; built plainly it replays the files and
//! directories named on its command line (the corpus, saved crashes).

#[cfg(fuzzing)]
fn main() {
    afl::fuzz!(|data: &[u8]| armbond_fuzz::drives(data));
}

#[cfg(not(fuzzing))]
fn main() -> std::process::ExitCode {
    armbond_fuzz::replay("drives", armbond_fuzz::drives)
}
