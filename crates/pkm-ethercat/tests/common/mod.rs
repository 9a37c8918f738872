//! The veth rig shared by the tests: the virtual drives (`pkm-vdrives`) in their own network
//! namespace, the master's end of a veth pair here (needs root and `ip`: the tests skip with
//! a printed reason otherwise).
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command as Proc, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pkm_ethercat::Hardware;

/// One bus at a time: the machine may have two cores only.
pub static SERIAL: Mutex<()> = Mutex::new(());

pub const RATE: f64 = 1000.0;
/// The loop's period at [`RATE`].
pub const PERIOD: std::time::Duration = std::time::Duration::from_millis(1);

pub fn example() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/hw/veloce-example.toml")
}

pub fn skip_reason() -> Option<String> {
    let uid = Proc::new("id").arg("-u").output().ok()?;
    if String::from_utf8_lossy(&uid.stdout).trim() != "0" {
        return Some("not root (network namespaces and raw sockets need root)".into());
    }
    match Proc::new("ip").arg("-V").output() {
        Ok(o) if o.status.success() => {}
        _ => return Some("no `ip` command (iproute2)".into()),
    }
    // network namespaces may be refused (a container without the capability)
    let probe = format!("pkmt-probe-{}", std::process::id());
    let ok = Proc::new("ip")
        .args(["netns", "add", &probe])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    let _ = Proc::new("ip")
        .args(["netns", "del", &probe])
        .stderr(Stdio::null())
        .status();
    if !ok {
        return Some("`ip netns add` refused here".into());
    }
    None
}

/// A veth pair: the master's end here, the drives' end in a namespace, with the virtual
/// drives running there.
pub struct Rig {
    pub ns: String,
    pub iface: String,
    pub child: Child,
    /// The lines the virtual drives printed (stderr).
    pub log: Arc<Mutex<Vec<String>>>,
}

pub fn ip(args: &[&str]) {
    let st = Proc::new("ip").args(args).status().expect("ip");
    assert!(st.success(), "ip {args:?}");
}

impl Rig {
    pub fn new(tag: &str, extra: &[&str]) -> Rig {
        let ns = format!("pkmt-{tag}-{}", std::process::id());
        let iface = format!("pkm{tag}m");
        let peer = format!("pkm{tag}d");
        let _ = Proc::new("ip")
            .args(["netns", "del", &ns])
            .stderr(Stdio::null())
            .status();
        let _ = Proc::new("ip")
            .args(["link", "del", &iface])
            .stderr(Stdio::null())
            .status();
        ip(&["netns", "add", &ns]);
        ip(&[
            "link", "add", &iface, "type", "veth", "peer", "name", &peer, "netns", &ns,
        ]);
        ip(&["link", "set", &iface, "up"]);
        ip(&["-n", &ns, "link", "set", &peer, "up"]);
        let hw = example();
        let mut cmd = Proc::new("ip");
        cmd.args([
            "netns",
            "exec",
            &ns,
            env!("CARGO_BIN_EXE_pkm-vdrives"),
            "--iface",
            &peer,
            "--hw",
        ])
        .arg(&hw)
        .args([
            "--scenario",
            "paper-s1",
            "--rate",
            "1000",
            "--duration",
            "0.5",
            "--idle-s",
            "30",
        ])
        .args(extra)
        .stderr(Stdio::piped());
        let mut child = cmd.spawn().expect("pkm-vdrives");
        // wait for its socket
        let err = child.stderr.take().unwrap();
        let mut lines = BufReader::new(err).lines();
        loop {
            match lines.next() {
                Some(Ok(l)) if l.contains("listening on") => break,
                Some(Ok(_)) => continue,
                other => panic!("pkm-vdrives did not start: {other:?}"),
            }
        }
        let log = Arc::new(Mutex::new(Vec::new()));
        let sink = log.clone();
        std::thread::spawn(move || {
            for l in lines.map_while(Result::ok) {
                sink.lock().unwrap_or_else(|e| e.into_inner()).push(l);
            }
        });
        Rig { ns, iface, child, log }
    }

    /// The first line the virtual drives printed that contains `pat`, waiting up to `limit`
    /// for it.
    pub fn wait_for_line(&self, pat: &str, limit: Duration) -> Option<String> {
        let t0 = Instant::now();
        loop {
            if let Some(l) = self
                .log
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .iter()
                .find(|l| l.contains(pat))
            {
                return Some(l.clone());
            }
            if t0.elapsed() > limit {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = Proc::new("ip").args(["link", "del", &self.iface]).status();
        let _ = Proc::new("ip").args(["netns", "del", &self.ns]).status();
    }
}

/// The example file, with a sync-manager watchdog of 1 s: a busy machine's stall between two
/// lockstep cycles must not trip it (the watchdog's own test sets a short one).
pub fn hw() -> Hardware {
    let mut hw = Hardware::load(&example()).unwrap();
    hw.watchdog_ms = 1000;
    hw
}
