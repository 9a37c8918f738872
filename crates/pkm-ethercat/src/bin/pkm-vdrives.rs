//! `pkm-vdrives`: virtual CiA 402 drives on a network interface (test support), driving the
//! simulated robot of a scenario.
//!
//! ```text
//! pkm-vdrives --iface IFACE --hw HW.toml --scenario paper-s1 [--rate HZ] [--duration S]
//!             [--drives K] [--fault drive:STEP:AXIS:CODE|safeop:STEP:AXIS|wkc:STEP:AXIS|linkdown:STEP]...
//!             [--idle-s S] [--counts-per-rev C]
//! ```
//!
//! `--counts-per-rev` sets the simulated robot's encoder (the scenario's
//! `sensors.counts_per_rev`), for a plant whose encoder is the hardware file's.
//!
//! Exit codes: 0 after `--idle-s` seconds without a frame (or a link-down fault), 2 bad input,
//! 1 a socket failure.

use std::process::ExitCode;
use std::time::Duration;

use pkm_ethercat::vdrive::{serve, Fault, VirtualBus};
use pkm_ethercat::Hardware;
use pkm_model::AnyRobot;
use pkm_sim::run::{load_robot, Prepared};

struct Args {
    iface: String,
    hw: String,
    scenario: String,
    rate: Option<f64>,
    duration: Option<f64>,
    drives: Option<usize>,
    faults: Vec<Fault>,
    idle_s: f64,
    counts_per_rev: Option<f64>,
}

fn parse() -> Result<Args, String> {
    let mut a = Args {
        iface: String::new(),
        hw: String::new(),
        scenario: String::new(),
        rate: None,
        duration: None,
        drives: None,
        faults: Vec::new(),
        idle_s: 10.0,
        counts_per_rev: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut v = || it.next().ok_or_else(|| format!("{k} needs a value"));
        let num = |s: String| s.parse::<f64>().map_err(|_| format!("{k}: `{s}` is not a number"));
        match k.as_str() {
            "--iface" => a.iface = v()?,
            "--hw" => a.hw = v()?,
            "--scenario" => a.scenario = v()?,
            "--rate" => a.rate = Some(num(v()?)?),
            "--duration" => a.duration = Some(num(v()?)?),
            "--drives" => a.drives = Some(num(v()?)? as usize),
            "--fault" => a.faults.push(Fault::parse(&v()?)?),
            "--idle-s" => a.idle_s = num(v()?)?,
            "--counts-per-rev" => a.counts_per_rev = Some(num(v()?)?),
            _ => return Err(format!("unknown argument `{k}`")),
        }
    }
    if a.iface.is_empty() || a.hw.is_empty() || a.scenario.is_empty() {
        return Err("--iface, --hw and --scenario are required".into());
    }
    if !(a.idle_s.is_finite() && a.idle_s > 0.0 && a.idle_s <= 3600.0) {
        return Err("--idle-s: allowed 0 < S ≤ 3600".into());
    }
    Ok(a)
}

fn run_n<const N: usize>(
    robot: pkm_model::robot::Robot<N>,
    sc: &pkm_sim::scenario::Scenario,
    base: Option<&std::path::Path>,
    hw: &Hardware,
    a: &Args,
) -> Result<(), (u8, String)> {
    let prepared = Prepared::<N>::new(robot, sc, base).map_err(|e| (2, e.to_string()))?;
    let plant = pkm_plant::SimPlant::new(&prepared).map_err(|e| (2, e.to_string()))?;
    let drives = a.drives.unwrap_or(N);
    let mut bus = VirtualBus::<N>::new(hw, drives, plant, prepared.table.ts, a.faults.clone()).map_err(|e| (2, e))?;
    eprintln!(
        "pkm-vdrives: {drives} virtual drives on {} ({} at {} Hz)",
        a.iface, sc.name, sc.control_rate
    );
    let s = serve(&mut bus, &a.iface, Duration::from_secs_f64(a.idle_s), u64::MAX).map_err(|e| (1, e))?;
    eprintln!(
        "pkm-vdrives: {} frames, {} plant steps{}",
        s.frames,
        s.steps,
        if s.link_down { ", link taken down" } else { "" }
    );
    Ok(())
}

fn main() -> ExitCode {
    let a = match parse() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let r = (|| {
        let hw = Hardware::load(std::path::Path::new(&a.hw)).map_err(|e| (2, e.to_string()))?;
        let (mut sc, base) = pkm_sim::scenario::load(&a.scenario).map_err(|e| (2u8, e.to_string()))?;
        if let Some(r) = a.rate {
            sc.control_rate = r;
            sc.metrics.record_rate = sc.metrics.record_rate.min(r);
        }
        if let Some(d) = a.duration {
            sc.duration = d;
        }
        if let Some(c) = a.counts_per_rev {
            sc.sensors.counts_per_rev = c;
        }
        match load_robot(&sc, base.as_deref()).map_err(|e| (2, e.to_string()))? {
            AnyRobot::Three(r) => run_n::<3>(*r, &sc, base.as_deref(), &hw, &a),
            AnyRobot::Four(r) => run_n::<4>(*r, &sc, base.as_deref(), &hw, &a),
        }
    })();
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err((code, e)) => {
            eprintln!("error: {e}");
            ExitCode::from(code)
        }
    }
}
