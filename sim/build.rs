//! Generates FFI bindings to Debian's MuJoCo 2.2.2 (`libmujoco-dev`) and links `libmujoco`.

use std::path::{Path, PathBuf};

const HEADER_DIR: &str = "/usr/include/mujoco";

fn main() {
    let include = std::env::var("MUJOCO_INCLUDE_DIR").unwrap_or_else(|_| HEADER_DIR.to_string());
    println!("cargo:rerun-if-env-changed=MUJOCO_INCLUDE_DIR");
    println!("cargo:rerun-if-changed=build.rs");
    let header = Path::new(&include).join("mujoco.h");
    if !header.exists() {
        // One clear line: what is missing and how to get it.
        panic!(
            "MuJoCo headers not found at {}: install Debian's MuJoCo 2.2.2 with `apt-get install libmujoco-dev libclang-dev` (or run `./x setup`)",
            header.display()
        );
    }
    println!("cargo:rustc-link-lib=dylib=mujoco");
    let bindings = bindgen::Builder::default()
        .header(header.to_string_lossy())
        .clang_arg(format!("-I{include}"))
        .allowlist_function("mj_.*|mju_.*|mjv_.*|mjr_.*")
        .allowlist_type("mj.*")
        .allowlist_var("mj.*|mju_.*")
        .blocklist_function("mjui_.*")
        .derive_default(true)
        .layout_tests(false)
        .generate_comments(false)
        .generate()
        .unwrap_or_else(|e| {
            panic!("bindgen failed on {}: {e}; is `libclang-dev` installed? (`apt-get install libclang-dev`)", header.display())
        });
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    bindings
        .write_to_file(out.join("bindings.rs"))
        .expect("writing bindings.rs into OUT_DIR");
}
