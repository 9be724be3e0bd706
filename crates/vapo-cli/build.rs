//! Keeps libtorch_cuda in the `vapo` binary and this crate's tests, so `--device cuda` works.
//!
//! The same line as crates/vapo-affordance/build.rs, which explains it: the linker's
//! `--as-needed` drops the CUDA part of libtorch, and cargo applies a build script's
//! `rustc-link-arg` only to its own package's binaries, so every binary crate needs it.

use std::env;
use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    println!("cargo:rerun-if-env-changed=LIBTORCH_LIB");
    let lib_dir = match (env::var_os("LIBTORCH_LIB"), env::var_os("LIBTORCH")) {
        (Some(lib), _) => PathBuf::from(lib).join("lib"),
        (None, Some(libtorch)) => PathBuf::from(libtorch).join("lib"),
        (None, None) => return,
    };
    if lib_dir.join("libtorch_cuda.so").exists() {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
    }
}
