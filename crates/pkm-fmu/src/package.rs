//! The `.fmu` archive: `modelDescription.xml`, the binary under `binaries/x86_64-linux/`
//! (named after the model identifier) and the spec under `resources/`. Written to a temporary
//! file beside the target and renamed, so that a failed export leaves nothing behind.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::model::Instance;
use crate::spec::{FmuSpec, FMU_TOML, SCENARIO_TOML};
use crate::xml::model_description;
use crate::FmuError;

/// The FMI platform tuple of the machine this library was built for (the only one an export
/// from it can pack: the binary is this machine's).
pub fn platform() -> &'static str {
    match (std::env::consts::ARCH, std::env::consts::OS) {
        ("x86_64", "linux") => "x86_64-linux",
        ("aarch64", "linux") => "aarch64-linux",
        ("x86_64", "windows") => "x86_64-windows",
        ("x86_64", "macos") => "x86_64-darwin",
        ("aarch64", "macos") => "aarch64-darwin",
        _ => "unknown",
    }
}

/// The file name of the FMU library built by cargo on this platform (`libpkm_fmu.so`).
pub fn library_file_name() -> String {
    format!(
        "{}pkm_fmu{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    )
}

/// What an export wrote.
#[derive(Debug, Clone)]
pub struct Exported {
    /// The archive.
    pub path: PathBuf,
    /// Its size (bytes).
    pub bytes: u64,
    /// Number of variables.
    pub variables: usize,
    /// The model identifier.
    pub model_identifier: &'static str,
}

/// The model description of `spec` (checks the spec completely: the scenario prepares and the
/// law builds).
pub fn describe(spec: &FmuSpec) -> Result<String, FmuError> {
    let inst = Instance::new(spec.clone())?;
    Ok(model_description(spec, inst.variables(), inst.steps()))
}

/// Writes the FMU of `spec` to `out`, with `library` (the built `libpkm_fmu`) as its binary.
pub fn write_fmu(spec: &FmuSpec, library: &Path, out: &Path) -> Result<Exported, FmuError> {
    let inst = Instance::new(spec.clone())?;
    let xml = model_description(spec, inst.variables(), inst.steps());
    let binary = std::fs::read(library).map_err(|e| {
        FmuError::Write(format!(
            "cannot read the FMU library {}: {e} (build it with `cargo build --release -p pkm-fmu`, or give its path with --library)",
            library.display()
        ))
    })?;
    let dir = out
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        out.file_name().and_then(|n| n.to_str()).unwrap_or("fmu"),
        std::process::id()
    ));
    let werr = |e: &dyn std::fmt::Display| FmuError::Write(format!("cannot write {}: {e}", out.display()));
    let result = (|| -> Result<(), FmuError> {
        let file = std::fs::File::create(&tmp).map_err(|e| werr(&e))?;
        let mut z = zip::ZipWriter::new(file);
        let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
        let ext = std::env::consts::DLL_SUFFIX;
        let kind = spec.kind_toml();
        let entries: [(String, &[u8]); 4] = [
            ("modelDescription.xml".into(), xml.as_bytes()),
            (
                format!("binaries/{}/{}{ext}", platform(), spec.model_identifier()),
                &binary,
            ),
            (format!("resources/{FMU_TOML}"), kind.as_bytes()),
            (format!("resources/{SCENARIO_TOML}"), spec.scenario_toml.as_bytes()),
        ];
        for (name, data) in entries {
            z.start_file(name, opts).map_err(|e| werr(&e))?;
            z.write_all(data).map_err(|e| werr(&e))?;
        }
        let f = z.finish().map_err(|e| werr(&e))?;
        f.sync_all().map_err(|e| werr(&e))?;
        std::fs::rename(&tmp, out).map_err(|e| werr(&e))?;
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result?;
    let bytes = std::fs::metadata(out).map(|m| m.len()).unwrap_or(0);
    Ok(Exported {
        path: out.to_path_buf(),
        bytes,
        variables: inst.variables().len(),
        model_identifier: spec.model_identifier(),
    })
}
