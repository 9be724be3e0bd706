//! Keeps libtorch_cuda linked into `vapo` (vapo-affordance's build script), and embeds the
//! artefacts shipped in assets/pretrained, so that `vapo` finds them wherever it is installed
//! or copied.
//!
//! Every subdirectory of assets/pretrained is one artefact (an affordance run, an exported
//! policy); all its files are embedded except the Adam state, which only resuming a training
//! reads. `$OUT_DIR/pretrained_files.rs` lists them as `(artefact/file, bytes)`, in name
//! order, for `src/pretrained.rs`. An artefact added to assets/pretrained is embedded by the
//! next build.

#[path = "../vapo-affordance/build.rs"]
mod link_torch;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn main() {
    link_torch::main();
    // The included script is not this package's, so cargo does not watch it by itself.
    println!("cargo:rerun-if-changed=../vapo-affordance/build.rs");
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("set by cargo"));
    let assets = manifest.join("../../assets/pretrained");
    println!("cargo:rerun-if-changed={}", assets.display());
    let mut list = String::from("&[\n");
    for artefact in sorted_entries(&assets).into_iter().filter(|p| p.is_dir()) {
        for file in sorted_entries(&artefact) {
            let name = file.file_name().unwrap().to_string_lossy().into_owned();
            if !file.is_file() || name.ends_with(".adam.safetensors") {
                continue;
            }
            let artefact_name = artefact.file_name().unwrap().to_string_lossy();
            let absolute = file.canonicalize().expect("an asset file resolves");
            writeln!(
                list,
                "    ({:?}, include_bytes!({:?})),",
                format!("{artefact_name}/{name}"),
                absolute.display().to_string()
            )
            .unwrap();
        }
    }
    list.push(']');
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("set by cargo"));
    std::fs::write(out.join("pretrained_files.rs"), list).expect("OUT_DIR is writable");
}

/// The entries of `dir` in name order (none when it is missing).
fn sorted_entries(dir: &Path) -> Vec<PathBuf> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|entries| entries.filter_map(|e| e.ok()).map(|e| e.path()).collect())
        .unwrap_or_default();
    entries.sort();
    entries
}
