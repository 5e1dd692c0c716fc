//! Links the binaries, tests and doctests of this package against the MuJoCo library that `scripts/setup`
//! installed, with an rpath so they start without LD_LIBRARY_PATH. mujoco-rs sets no rpath itself, and an rpath set
//! in a dependency's build script does not carry over to this package's artefacts.
use std::path::PathBuf;

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo::rerun-if-changed=build.rs");
    let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR").map(PathBuf::from) else {
        fail("MUJOCO_DYNAMIC_LINK_DIR is not set (it comes from .cargo/config.toml)");
    };
    let library = dir.join("libmujoco.so");
    if !library.exists() {
        fail(&format!(
            "the MuJoCo library is missing: {} does not exist",
            library.display()
        ));
    }
    // The canonical path, so that the same library gives the same instruction however the variable spells it
    // (an instruction that changes between builds would make every build rerun this script and the crate).
    let dir = dir.canonicalize().unwrap_or(dir);
    println!(
        "cargo::rerun-if-changed={}",
        dir.join("libmujoco.so").display()
    );
    println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
}

fn fail(why: &str) -> ! {
    eprintln!(
        "\nesfp: {why}.\nesfp: run `scripts/setup` once (it installs MuJoCo, ONNX Runtime and the models), then build again.\n"
    );
    std::process::exit(1);
}
