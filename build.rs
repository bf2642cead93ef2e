//! Links Debian's MuJoCo 2.2.2 and says what to install when it is missing.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    let header = std::path::Path::new("/usr/include/mujoco/mujoco.h");
    let libs = [
        "/usr/lib/x86_64-linux-gnu/libmujoco.so",
        "/usr/lib/aarch64-linux-gnu/libmujoco.so",
        "/usr/lib/libmujoco.so",
    ];
    if !header.exists() || !libs.iter().any(|l| std::path::Path::new(l).exists()) {
        println!(
            "cargo:warning=MuJoCo 2.2.2 not found (/usr/include/mujoco/mujoco.h, libmujoco.so): \
             run scripts/setup.sh, or `apt-get install libmujoco-dev` on Debian 12"
        );
    }
    println!("cargo:rustc-link-lib=dylib=mujoco");
}
