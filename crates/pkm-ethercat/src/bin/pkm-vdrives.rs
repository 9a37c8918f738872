//! `pkm-vdrives`: virtual CiA 402 drives on a network interface (test support), driving the
//! simulated robot of a scenario.
//!
//! ```text
//! pkm-vdrives --iface IFACE --hw HW.toml --scenario paper-s1 [--rate HZ] [--duration S]
//!             [--drives K] [--fault drive:STEP:AXIS:CODE|safeop:STEP:AXIS|wkc:STEP:AXIS|linkdown:STEP]...
//!             [--idle-s S] [--counts-per-rev C] [--dc optional|required|none] [--period-ns NS]
//! ```
//!
//! `--dc`: the drives' distributed clock: `optional` (the default) accepts SAFE-OP with or
//! without SYNC0, `required` refuses SAFE-OP unless SYNC0 is active (AL status code 0x0030),
//! `none` has no distributed clock at all. `--period-ns` is the drives' period (default the
//! control period): an active SYNC0 with another cycle is refused at SAFE-OP (AL status code
//! 0x0036). When it stops, each drive's AL state and SYNC0 configuration is printed.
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
    dc: Option<String>,
    period_ns: Option<f64>,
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
        dc: None,
        period_ns: None,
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
            "--dc" => match v()?.as_str() {
                d @ ("optional" | "required" | "none") => a.dc = Some(d.into()),
                d => return Err(format!("--dc {d}: allowed optional, required, none")),
            },
            "--period-ns" => {
                let p = num(v()?)?;
                if !(p.fract() == 0.0 && (1.0..=u32::MAX as f64).contains(&p)) {
                    return Err(format!(
                        "--period-ns {p}: allowed a whole number of ns, 1 to {}",
                        u32::MAX
                    ));
                }
                a.period_ns = Some(p);
            }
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
    if let Some(first) = bus.escs.first() {
        let mut dc = first.dc();
        match a.dc.as_deref() {
            Some("required") => dc.required = true,
            Some("none") => dc.supported = false,
            _ => {}
        }
        if let Some(p) = a.period_ns {
            dc.period_ns = p as u32;
        }
        bus.set_dc(dc);
    }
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
    for l in bus.dc_lines() {
        eprintln!("pkm-vdrives: {l}");
    }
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
