//! `pkm export fmu`: a controller or the simulated robot of a scenario as an FMI 3.0
//! co-simulation FMU (docs/fmi.md).

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use pkm_fmu::package::{library_file_name, write_fmu};
use pkm_fmu::{FmuError, FmuKind, FmuSpec};
use pkm_sim::scenario;

use crate::CliError;

/// `pkm export ...`.
#[derive(Subcommand, Debug)]
pub enum ExportCmd {
    /// An FMI 3.0 co-simulation FMU of one controller (`--controller LABEL`) or of the
    /// simulated robot (`--plant`) of a scenario.
    Fmu(FmuArgs),
}

/// `pkm export fmu`.
#[derive(Args, Debug)]
pub struct FmuArgs {
    /// Scenario: a built-in name or a TOML file.
    #[arg(long)]
    scenario: String,
    /// The controller's label in the scenario (e.g. "Adaptive TSM").
    #[arg(long, conflicts_with = "plant", required_unless_present = "plant")]
    controller: Option<String>,
    /// The simulated robot (plant, sensors, actuators) instead of a controller.
    #[arg(long)]
    plant: bool,
    /// Override the scenario's duration (s): the FMU's reference covers [0, duration].
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// The FMU file to write (default: NAME.fmu in the current directory, NAME from the
    /// scenario and the controller or "plant").
    #[arg(short = 'o', long = "out")]
    out: Option<PathBuf>,
    /// The FMU binary to pack (default: libpkm_fmu.so beside this pkm executable, as
    /// `cargo build --release` leaves it).
    #[arg(long)]
    library: Option<PathBuf>,
}

fn default_library() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    let dir = exe.parent().unwrap_or(Path::new("."));
    let beside = dir.join(library_file_name());
    // beside the executable (`cargo build` puts it there); in `deps/` when only the tests built
    // it; a test binary itself lives in `deps/`
    [beside.clone(), dir.join("deps").join(library_file_name())]
        .into_iter()
        .chain(dir.parent().map(|p| p.join(library_file_name())))
        .find(|p| p.exists())
        .unwrap_or(beside)
}

/// Runs `pkm export`.
pub fn run(cmd: &ExportCmd) -> Result<(), CliError> {
    let ExportCmd::Fmu(a) = cmd;
    let (mut sc, base) = scenario::load(&a.scenario).map_err(|e| CliError::Input(e.to_string()))?;
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(CliError::Input(format!("--duration {d}: a positive number of seconds")));
        }
        sc.duration = d;
        sc.validate().map_err(|e| CliError::Input(sc.located(e).to_string()))?;
    }
    let kind = match &a.controller {
        Some(label) => FmuKind::Controller { label: label.clone() },
        None => FmuKind::Plant,
    };
    let spec = FmuSpec::new(kind, &sc, base.as_deref()).map_err(|e| CliError::Input(e.to_string()))?;
    let out = a.out.clone().unwrap_or_else(|| {
        let what = a.controller.as_deref().unwrap_or("plant");
        PathBuf::from(format!("{}-{}.fmu", sc.name, pkm_sim::output::slug(what)))
    });
    if out.extension().and_then(|e| e.to_str()) != Some("fmu") {
        return Err(CliError::Input(format!(
            "-o {}: an FMU file name ends in .fmu",
            out.display()
        )));
    }
    let library = a.library.clone().unwrap_or_else(default_library);
    if !library.exists() {
        return Err(CliError::Input(format!(
            "the FMU library {} does not exist: build it with `cargo build --release -p pkm-fmu` (or give its path with --library)",
            library.display()
        )));
    }
    match write_fmu(&spec, &library, &out) {
        Ok(e) => {
            out!(
                "wrote {} ({:.1} MB, {} variables, model identifier {}, step {} s, {} s of reference)",
                e.path.display(),
                e.bytes as f64 / 1e6,
                e.variables,
                e.model_identifier,
                spec.ts(),
                sc.duration
            );
            Ok(())
        }
        Err(FmuError::Write(m)) => Err(CliError::Failed(m)),
        Err(e) => Err(CliError::Input(e.to_string())),
    }
}
