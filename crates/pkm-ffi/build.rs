//! Gives `libpkm_ffi.so` its SONAME on Linux, so that a program linked with it records the
//! library's name (not the path it was linked from) and the dynamic loader finds it by name.
//! The name carries no version: the ABI version is checked at run time (`pkm_abi_version()`
//! against the header's `PKM_ABI_VERSION`).

fn main() {
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        println!("cargo:rustc-cdylib-link-arg=-Wl,-soname,libpkm_ffi.so");
    }
    println!("cargo:rerun-if-changed=build.rs");
}
