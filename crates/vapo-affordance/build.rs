//! Keeps libtorch_cuda in the binaries of the package running it (vapo-affordance's tests and
//! examples, and vapo-cli's `vapo`, whose build script calls this `main`).
//!
//! torch-sys asks for `-ltorch_cuda`, but the linker's default `--as-needed` drops it because no
//! symbol of it is referenced directly, and then tch reports no CUDA even on a GPU machine.
//! Linking it with `--no-as-needed` keeps its CUDA hooks registered. The flag is only emitted
//! when the libtorch in use ships libtorch_cuda, so CPU-only libtorch builds are unaffected.
//! Cargo applies `rustc-link-arg` to the running package's own binaries only, which is why
//! vapo-cli's build script calls this one's `main` too.
//!
//! Untested on a real GPU: no GPU machine was available when this was written.

use std::env;
use std::path::PathBuf;

pub fn main() {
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
