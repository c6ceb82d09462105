//! Puts this board's memory.x on the linker's search path (a link-search line, `-L DIR`:
//! flip-link, the linker, finds memory.x only in that form; nothing links this package).
use std::{env, fs, path::PathBuf};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("OUT_DIR"));
    fs::copy("memory.x", out.join("memory.x")).expect("copy memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
}
