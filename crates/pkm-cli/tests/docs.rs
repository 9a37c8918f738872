//! The documentation's code blocks, run; and the documentation stands alone.
//!
//! **Shell blocks.** Every ```` ```sh ```` and ```` ```bash ```` block of `README.md` and
//! `docs/*.md` is cut into commands (a trailing `\` joins lines; a `#` at the start of a word
//! starts a comment). Each block runs, command after command, with `sh -c` in a fresh directory
//! laid out as a clone's root: `scenarios/`, `examples/` and `include/` of the repository,
//! `studies/` as copies (see below), `pkm` on the `PATH` and as `target/release/pkm` (both the
//! binary this test was built with), and `cargo run --release --` read as `pkm`. Every command
//! must exit 0 within [`TIMEOUT`]. What is changed, so that the test runs in seconds:
//!
//! - `pkm reproduce`, `pkm simulate` and `pkm rt` run for [`DURATION`] seconds of simulated time
//!   (their `--duration` is set, or replaced), or for the duration [`DURATIONS`] gives a command
//!   that needs more (a log for `pkm identify`);
//! - the studies in `studies/` run with `duration = DURATION` (set in each copy; a study that is
//!   already shorter keeps its own) and
//!   their windows cut to it.
//!
//! A line is a **synopsis**, not a command, when it holds `[`, `|`, `...` or `…` (the README's
//! "What it gives you"): it is not run, but every `--flag` it names must be in the `--help` of
//! its command. A command that is not a `pkm` command must be listed in [`LINES`] (to run it, to
//! run it in the background, or why it is not run); a block that cannot run here (real time,
//! hardware, a cluster) is listed in [`SKIPPED_BLOCKS`] with the reason. So a new block runs by
//! default, and an entry of either list that matches nothing fails the test.
//!
//! **Other blocks.** The controllers' TOML blocks of docs/controllers.md are checked as the
//! controllers of a scenario (`pkm scenario check`); docs/model.md's robot file is the output of
//! `pkm robot show veloce`. Python blocks are run by the Python package's tests
//! (`crates/pkm-py/tests/test_docs.py`), after the package is installed. Rust, C and C++ blocks
//! are excerpts of a program (an S-function, a ros2_control controller, a loop) and are not
//! compiled here; `text` blocks, unlabelled blocks and YAML are not code a user runs.
//!
//! **Standing alone.** No file of the repository mentions a file a clone does not have (see
//! [`nothing_points_outside_the_repository`]).

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Simulated seconds of a `pkm reproduce`, `simulate` or `rt` command, and of a study's runs.
const DURATION: f64 = 0.3;
/// Commands that need a longer run, by the start of their text.
const DURATIONS: &[(&str, f64)] = &[
    // `pkm identify` needs a log of several periods of the excitation (its period is 2 s)
    ("pkm simulate excitation", 6.0),
    ("target/release/pkm simulate excitation", 6.0),
];
/// The longest a command may take.
const TIMEOUT: Duration = Duration::from_secs(600);

/// How a listed command is treated.
#[derive(Debug, Clone, Copy)]
enum Treat {
    /// Run it as written (a command that is not `pkm`).
    Run,
    /// Start it, wait until it says `listening on`, run the block's next commands, stop it.
    Background,
    /// Do not run it, for this reason.
    Skip(&'static str),
}

/// Commands with a treatment of their own, by their text (comments removed, continuation
/// lines joined with one space).
const LINES: &[(&str, Treat)] = &[
    (
        "python3 scripts/import-circles.py",
        Treat::Skip("the house's import check: .ci/run runs it on the source tree"),
    ),
    (
        "python3 scripts/house-sizes.py",
        Treat::Skip("the house's size check: .ci/run runs it on the source tree"),
    ),
    (
        ".venv/bin/python -m pytest -q -s crates/pkm-model/tests/mujoco",
        Treat::Skip("the MuJoCo tests: .ci/run runs them in its venv"),
    ),
    (
        ".venv/bin/python scripts/bench-vs-mujoco.py --rounds 3",
        Treat::Skip("a benchmark (timing), not a test"),
    ),
    ("callgrind_annotate --inclusive=yes cg.out", Treat::Skip("reads the profile of the callgrind line above")),
    ("cargo build -p pkm-cli", Treat::Skip("the build this test runs in: the test binary stands for it")),
    (
        "python3 -m venv .venv && .venv/bin/pip install mujoco numpy pytest",
        Treat::Skip("the MuJoCo test environment: .ci/run installs mujoco in its venv and runs the tests"),
    ),
    ("cargo build -p pkm-cli --release", Treat::Skip("a release build: the test binary stands for it")),
    (
        "valgrind --tool=callgrind --callgrind-out-file=cg.out target/release/pkm simulate paper-s1 --controller \"Adaptive TSM\" --duration 1 --quiet --out DIR",
        Treat::Skip("a profile: minutes under callgrind, a measurement, not a test"),
    ),
    (
        ".venv/bin/python scripts/bench-vs-mujoco.py --rounds 3 --steps 200000",
        Treat::Skip("a benchmark (timing), not a test"),
    ),
    (
        "cargo build --release",
        Treat::Skip("the build this test runs in: the test binary stands for target/release/pkm"),
    ),
    ("pip install fmpy", Treat::Skip("a Python package from PyPI: .ci/run installs it")),
    (
        "python examples/python/fmu_cosim.py atsm.fmu veloce.fmu --duration 2 --k1 900",
        Treat::Skip("needs PyPI's fmpy: crates/pkm-py/tests/test_fmu.py runs the example"),
    ),
    ("cargo test --release --workspace", Treat::Skip("the test suite this test is part of")),
    (
        "pip install ./crates/pkm-py",
        Treat::Skip("the Python package: .ci/run installs it and runs its tests, docs' Python blocks included"),
    ),
    (
        "pip install matplotlib && python examples/python/table3_rmse_c.py",
        Treat::Skip("needs the Python package: .ci/run runs the example (shortened) after installing it"),
    ),
    (
        "pip install matplotlib",
        Treat::Skip("a Python package from PyPI: .ci/run installs it"),
    ),
    (
        "pip install \"dask[distributed]\"",
        Treat::Skip("a Python package from PyPI: .ci/run installs it"),
    ),
    (
        "python examples/python/table3_rmse_c.py",
        Treat::Skip("needs the Python package: .ci/run runs the example (shortened) after installing it"),
    ),
    (
        "cargo build --release -p pkm-ffi",
        Treat::Skip("a release build: the C ABI's tests (crates/pkm-ffi/tests) build and link it"),
    ),
    (
        "make -C examples/c && examples/c/run-against-plant.sh",
        Treat::Skip("a real-time run of the C example (the wall clock): crates/pkm-ffi/tests compile it"),
    ),
    (
        "python -m venv .venv && .venv/bin/pip install maturin numpy pytest \"dask[distributed]\" matplotlib",
        Treat::Skip("the Python test environment: .ci/run makes the same one"),
    ),
    (
        ".venv/bin/pip install ./crates/pkm-py",
        Treat::Skip("the Python package: .ci/run installs it"),
    ),
    (
        "(cd crates/pkm-py/tests && ../../../.venv/bin/python -m pytest -q)",
        Treat::Skip("the Python tests: .ci/run runs them"),
    ),
    (
        "cargo bench -p pkm-control --bench controllers -- --warm-up-time 1 --measurement-time 2",
        Treat::Skip("a benchmark: minutes of measured timing, not a test"),
    ),
    (
        "cargo bench -p pkm-model --bench model -- --warm-up-time 1 --measurement-time 3",
        Treat::Skip("a benchmark: minutes of measured timing, not a test"),
    ),
    (
        "target/release/pkm plant serve --scenario paper-s1 --lockstep",
        Treat::Background,
    ),
    (
        "pkm plant serve --scenario paper-s1 --lockstep --bind 127.0.0.1:5500",
        Treat::Background,
    ),
    (
        "chromium --headless --no-sandbox --disable-gpu --use-angle=swiftshader --enable-unsafe-swiftshader --window-size=1280,800 --virtual-time-budget=20000 --screenshot=runs/replay.png \"file://$PWD/runs/paper-s1/replay.html#frame=8750\"",
        Treat::Skip(CHROMIUM),
    ),
    (
        "chromium --headless --no-sandbox --disable-gpu --use-angle=swiftshader --enable-unsafe-swiftshader --virtual-time-budget=20000 --dump-dom \"file://$PWD/runs/paper-s1/replay.html#frame=8750\" | grep -o \"<html[^>]*>\"",
        Treat::Skip(CHROMIUM),
    ),
    (
        "for i in 1 2 4 5 6 7 8; do pkm sweep studies/payload.toml --shard $i/8 --quiet; done",
        Treat::Run,
    ),
    (
        "python3 examples/python/pkm_client.py --plant udp://127.0.0.1:5500 --commands 2000",
        Treat::Run,
    ),
];

const CHROMIUM: &str = "needs chromium: scripts/replay-browser-test.sh (run by .ci/run) opens \
                        replays in headless chromium with the same flags";

/// Blocks that are not run, by their first command, with the reason.
const SKIPPED_BLOCKS: &[(&str, &str)] = &[
    (
        "cargo build --release -p pkm-ffi",
        "docs/embedding.md's build lines: `my_loop.c` is the reader's own program; the C ABI's \
         tests (crates/pkm-ffi/tests) compile and link C programs against both libraries",
    ),
    (
        "cargo build --release -p pkm-ffi -p pkm-cli",
        "a C controller in real time against `pkm plant serve`: two terminals and the wall \
         clock; crates/pkm-ffi/tests compile the C example",
    ),
    (
        "cd web/replay",
        "rebuilds the committed viewer with npm from the npm registry",
    ),
    (
        "#!/bin/bash",
        "a Slurm batch script: needs a Slurm cluster (the shard and merge commands it runs are \
         run by docs/studies.md's first block)",
    ),
    (
        "jid=$(sbatch --parsable sweep-payload.sbatch)",
        "submits to a Slurm cluster",
    ),
    (
        "sudo setcap cap_net_raw=eip target/release/pkm",
        "docs/ethercat.md's lab lines: real EtherCAT drives on a real port",
    ),
    (
        "sudo ip netns add drives",
        "root, a network namespace and a veth pair: crates/pkm-ethercat/tests/veth.rs runs \
         the same against the virtual drives",
    ),
];

/// A real-time block (the wall clock, two terminals): skipped, by the text of its first
/// command; `scripts/rt-timing.sh` runs real time on a machine that can.
const REAL_TIME: &str = "real time against a plant process (two terminals, the wall clock): \
                         not in `cargo test`; scripts/rt-timing.sh runs it";

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// A fenced block of a Markdown file.
struct Block {
    file: String,
    line: usize,
    lang: String,
    text: String,
}

fn markdown_files() -> Vec<PathBuf> {
    let root = repo();
    let mut files = vec![root.join("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    files.extend(docs);
    files
}

fn blocks() -> Vec<Block> {
    let root = repo();
    let mut out = Vec::new();
    for path in markdown_files() {
        let rel = path.strip_prefix(&root).unwrap().display().to_string();
        let text = std::fs::read_to_string(&path).unwrap();
        let mut open: Option<(usize, String, String, usize)> = None; // line, lang, text, indent
        for (i, line) in text.lines().enumerate() {
            let trimmed = line.trim_start();
            let indent = line.len() - trimmed.len();
            match &mut open {
                None => {
                    if let Some(lang) = trimmed.strip_prefix("```") {
                        open = Some((i + 1, lang.trim().to_string(), String::new(), indent));
                    }
                }
                Some((start, lang, body, ind)) => {
                    if trimmed.starts_with("```") {
                        out.push(Block {
                            file: rel.clone(),
                            line: *start,
                            lang: std::mem::take(lang),
                            text: std::mem::take(body),
                        });
                        open = None;
                    } else {
                        // the block's indentation (a block in a list item) is not content
                        let content = match line.get(..*ind) {
                            Some(pre) if pre.trim().is_empty() => &line[*ind..],
                            _ => line,
                        };
                        body.push_str(content);
                        body.push('\n');
                    }
                }
            }
        }
        assert!(open.is_none(), "{rel}: a code block is not closed");
    }
    out
}

/// Removes a shell comment: a `#` at the start of a word, outside quotes.
fn strip_comment(line: &str) -> &str {
    let (mut single, mut double) = (false, false);
    let mut prev_space = true;
    for (i, c) in line.char_indices() {
        match c {
            '\'' if !double => single = !single,
            '"' if !single => double = !double,
            '#' if !single && !double && prev_space => return line[..i].trim_end(),
            _ => {}
        }
        prev_space = c.is_whitespace();
    }
    line.trim_end()
}

/// The commands of a shell block with the line each starts on.
fn commands(block: &Block) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut pending: Option<(usize, String)> = None;
    for (i, raw) in block.text.lines().enumerate() {
        let line = strip_comment(raw).trim();
        let (part, cont) = match line.strip_suffix('\\') {
            Some(p) => (p.trim(), true),
            None => (line, false),
        };
        match &mut pending {
            Some((_, cmd)) if !part.is_empty() => {
                cmd.push(' ');
                cmd.push_str(part);
            }
            Some(_) => {}
            None if !part.is_empty() => pending = Some((block.line + 1 + i, part.to_string())),
            None => {}
        }
        if !cont {
            if let Some(p) = pending.take() {
                out.push(p);
            }
        }
    }
    if let Some(p) = pending {
        out.push(p);
    }
    // a shebang line is the block's first command for SKIPPED_BLOCKS
    if let Some(first) = block.text.lines().next() {
        if first.starts_with("#!") {
            out.insert(0, (block.line + 1, first.to_string()));
        }
    }
    out
}

/// `cargo run --release -- ARGS` is `pkm ARGS`.
fn as_pkm(cmd: &str) -> String {
    match cmd.strip_prefix("cargo run --release -- ") {
        Some(rest) => format!("pkm {rest}"),
        None => cmd.to_string(),
    }
}

fn is_pkm(cmd: &str) -> bool {
    cmd.starts_with("pkm ") || cmd.starts_with("target/release/pkm ")
}

fn is_synopsis(cmd: &str) -> bool {
    cmd.contains('[') || cmd.contains('|') || cmd.contains("...") || cmd.contains('…')
}

/// The words of a `pkm` command after the program's name.
fn pkm_words(cmd: &str) -> Vec<&str> {
    cmd.split_whitespace().skip(1).collect()
}

/// The command with its run shortened (see the module's documentation).
fn shortened(cmd: &str) -> String {
    let words = pkm_words(cmd);
    let sub = words.first().copied().unwrap_or("");
    if !matches!(sub, "reproduce" | "simulate" | "rt") {
        return cmd.to_string();
    }
    assert!(
        !cmd.contains(['>', '|', ';', '&']),
        "`{cmd}`: a run to shorten must be a single command"
    );
    let d = DURATIONS
        .iter()
        .find(|(prefix, _)| cmd.starts_with(prefix))
        .map_or(DURATION, |(_, d)| *d);
    let mut out: Vec<String> = Vec::new();
    let mut it = cmd.split(' ').peekable();
    let mut replaced = false;
    while let Some(w) = it.next() {
        out.push(w.to_string());
        if w == "--duration" {
            it.next();
            out.push(format!("{d}"));
            replaced = true;
        }
    }
    if !replaced {
        out.push("--duration".into());
        out.push(format!("{d}"));
    }
    out.join(" ")
}

/// The working directory of a block: a clone's root, as far as its commands need.
fn workdir() -> tempfile::TempDir {
    let root = repo();
    let dir = tempfile::tempdir().unwrap();
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_pkm"));
    for sub in ["scenarios", "examples", "include"] {
        std::os::unix::fs::symlink(root.join(sub), dir.path().join(sub)).unwrap();
    }
    std::fs::create_dir_all(dir.path().join("bin")).unwrap();
    std::os::unix::fs::symlink(&exe, dir.path().join("bin/pkm")).unwrap();
    std::fs::create_dir_all(dir.path().join("target/release")).unwrap();
    std::os::unix::fs::symlink(&exe, dir.path().join("target/release/pkm")).unwrap();
    let studies = dir.path().join("studies");
    std::fs::create_dir_all(&studies).unwrap();
    for e in std::fs::read_dir(root.join("studies")).unwrap() {
        let p = e.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(studies.join(p.file_name().unwrap()), shortened_study(&text)).unwrap();
    }
    dir
}

/// A study's text with `duration = DURATION` and its windows within it.
fn shortened_study(text: &str) -> String {
    let mut out = String::new();
    let mut top = true;
    let mut set = false;
    for line in text.lines() {
        let t = line.trim_start();
        if t.starts_with('[') {
            if top && !set {
                out.push_str(&format!("duration = {DURATION}\n"));
                set = true;
            }
            top = false;
        }
        if top && (t.starts_with("duration") || t.starts_with("window") || t.starts_with("steady_window")) {
            let key = t.split(['=', ' ']).next().unwrap();
            if key == "duration" {
                // a study shorter than DURATION keeps its own
                let own: f64 = t
                    .split('=')
                    .nth(1)
                    .and_then(|v| v.trim().parse().ok())
                    .unwrap_or(f64::MAX);
                out.push_str(&format!("duration = {}\n", own.min(DURATION)));
                set = true;
                continue;
            }
            if key == "window" || key == "steady_window" {
                let start = if key == "window" { 0.0 } else { DURATION / 2.0 };
                out.push_str(&format!("{key} = [{start}, {DURATION}]\n"));
                continue;
            }
        }
        out.push_str(line);
        out.push('\n');
    }
    if !set {
        out.insert_str(0, &format!("duration = {DURATION}\n"));
    }
    out
}

fn shell(cmd: &str, dir: &Path) -> Command {
    let path = format!(
        "{}:{}",
        dir.join("bin").display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let mut c = Command::new("sh");
    c.arg("-c").arg(cmd).current_dir(dir).env("PATH", path);
    c
}

fn tail(bytes: &[u8]) -> String {
    let s = String::from_utf8_lossy(bytes);
    let n = s.chars().count();
    s.chars().skip(n.saturating_sub(3000)).collect()
}

/// Runs a command to its end; the error says what went wrong, with its output.
fn run(cmd: &str, dir: &Path) -> Result<(), String> {
    let mut child = shell(cmd, dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start sh: {e}"))?;
    let (mut out, mut err) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
    let t_out = std::thread::spawn(move || {
        let mut v = Vec::new();
        out.read_to_end(&mut v).ok();
        v
    });
    let t_err = std::thread::spawn(move || {
        let mut v = Vec::new();
        err.read_to_end(&mut v).ok();
        v
    });
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if start.elapsed() > TIMEOUT {
            child.kill().ok();
            child.wait().ok();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let (out, err) = (t_out.join().unwrap(), t_err.join().unwrap());
    match status {
        Some(s) if s.success() => Ok(()),
        Some(s) => Err(format!(
            "exit status {s}\n--- stdout (end) ---\n{}\n--- stderr (end) ---\n{}",
            tail(&out),
            tail(&err)
        )),
        None => Err(format!(
            "did not finish within {TIMEOUT:?}\n--- stderr (end) ---\n{}",
            tail(&err)
        )),
    }
}

/// Starts a server command and waits until it says it listens.
fn start_background(cmd: &str, dir: &Path) -> Result<Child, String> {
    let mut child = shell(&format!("exec {cmd}"), dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start sh: {e}"))?;
    let (tx, rx) = mpsc::channel::<String>();
    let out = child.stdout.take().unwrap();
    let err = child.stderr.take().unwrap();
    let tx2 = tx.clone();
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    std::thread::spawn(move || {
        for l in BufReader::new(err).lines().map_while(Result::ok) {
            if tx2.send(l).is_err() {
                break;
            }
        }
    });
    let mut seen = Vec::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(120) {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(l) => {
                let ready = l.contains("listening on");
                seen.push(l);
                if ready {
                    // keep draining its output so that it never blocks on a full pipe
                    std::thread::spawn(move || while rx.recv().is_ok() {});
                    return Ok(child);
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if let Some(s) = child.try_wait().unwrap() {
                    return Err(format!("exited with {s} before listening:\n{}", seen.join("\n")));
                }
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                child.wait().ok();
                return Err(format!("ended before listening:\n{}", seen.join("\n")));
            }
        }
    }
    child.kill().ok();
    child.wait().ok();
    Err(format!("did not say `listening on` within 120 s:\n{}", seen.join("\n")))
}

/// The `--help` of a synopsis line's command names every flag the line names.
fn check_synopsis(cmd: &str) -> Result<(), String> {
    let words = pkm_words(cmd);
    let path: Vec<&str> = words
        .iter()
        .take_while(|w| w.chars().all(|c| c.is_ascii_lowercase() || c == '-') && !w.starts_with('-') && !w.is_empty())
        .copied()
        .collect();
    if path.is_empty() {
        return Err("names no command".into());
    }
    let out = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(&path)
        .arg("--help")
        .output()
        .unwrap();
    if !out.status.success() {
        return Err(format!(
            "`pkm {} --help` failed: {}",
            path.join(" "),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let help = String::from_utf8_lossy(&out.stdout);
    let mut missing = Vec::new();
    for w in cmd.split(|c: char| c.is_whitespace() || c == '[' || c == ']' || c == '|') {
        if let Some(flag) = w.strip_prefix("--") {
            let flag: String = flag
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                .collect();
            if !flag.is_empty() && !help.contains(&format!("--{flag}")) {
                missing.push(format!("--{flag}"));
            }
        }
    }
    if missing.is_empty() {
        Ok(())
    } else {
        Err(format!("`pkm {} --help` has no {}", path.join(" "), missing.join(", ")))
    }
}

fn python3() -> bool {
    Command::new("python3")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Every command of every shell block of the README and docs/ runs (see the module's
/// documentation for what is shortened and what is listed as not run).
#[test]
fn every_documented_command_runs() {
    let mut used_lines: BTreeMap<&str, usize> = LINES.iter().map(|(l, _)| (*l, 0)).collect();
    let mut used_blocks: BTreeMap<&str, usize> = SKIPPED_BLOCKS.iter().map(|(l, _)| (*l, 0)).collect();
    let mut failures = Vec::new();
    let mut ran = 0;
    let mut skipped = Vec::new();
    for block in blocks().into_iter().filter(|b| b.lang == "sh" || b.lang == "bash") {
        let cmds = commands(&block);
        let Some((_, first)) = cmds.first() else {
            failures.push(format!("{}:{}: an empty shell block", block.file, block.line));
            continue;
        };
        if let Some((k, n)) = used_blocks.iter_mut().find(|(k, _)| **k == first.as_str()) {
            *n += 1;
            let why = SKIPPED_BLOCKS.iter().find(|(f, _)| f == k).unwrap().1;
            skipped.push(format!("{}:{}: {why}", block.file, block.line));
            continue;
        }
        // real time: a block that serves a plant without --lockstep
        if cmds
            .iter()
            .any(|(_, c)| c.contains("plant serve") && !c.contains("--lockstep"))
        {
            skipped.push(format!("{}:{}: {REAL_TIME}", block.file, block.line));
            continue;
        }
        let dir = workdir();
        let mut background: Vec<Child> = Vec::new();
        for (line, cmd) in &cmds {
            let at = format!("{}:{line}: `{cmd}`", block.file);
            let treat = used_lines.iter_mut().find(|(k, _)| **k == cmd.as_str()).map(|(k, n)| {
                *n += 1;
                LINES.iter().find(|(l, _)| l == k).unwrap().1
            });
            let pkm = as_pkm(cmd);
            let result = match treat {
                Some(Treat::Skip(why)) => {
                    skipped.push(format!("{at}: {why}"));
                    continue;
                }
                Some(Treat::Background) => start_background(&shortened(&pkm), dir.path()).map(|c| background.push(c)),
                Some(Treat::Run) if cmd.starts_with("python3 ") && !python3() => {
                    eprintln!("SKIPPED {at}: python3 is not installed");
                    continue;
                }
                Some(Treat::Run) => run(cmd, dir.path()),
                None if is_pkm(&pkm) && is_synopsis(&pkm) => check_synopsis(&pkm),
                None if is_pkm(&pkm) => run(&shortened(&pkm), dir.path()),
                None => Err("not a `pkm` command: list it in LINES (run it, or say why not)".into()),
            };
            ran += 1;
            if let Err(e) = result {
                failures.push(format!("{at}: {e}"));
                break;
            }
        }
        for mut c in background {
            c.kill().ok();
            c.wait().ok();
        }
    }
    for (k, n) in used_lines.iter().chain(used_blocks.iter()) {
        if *n == 0 {
            failures.push(format!(
                "`{k}` is listed in docs.rs but no documented command is it any more: remove it"
            ));
        }
    }
    eprintln!(
        "{ran} documented commands run or checked; not run:\n  {}",
        skipped.join("\n  ")
    );
    assert!(ran >= 20, "only {ran} documented commands were found");
    assert!(
        failures.is_empty(),
        "documented commands that fail:\n\n{}",
        failures.join("\n\n")
    );
}

/// The controllers of docs/controllers.md's TOML blocks are valid controllers of a scenario.
#[test]
fn the_documented_controller_tables_are_valid() {
    let root = repo();
    let base = std::fs::read_to_string(root.join("scenarios/paper-s1.toml")).unwrap();
    let cut = base.find("\n[controllers").expect("paper-s1 has controllers") + 1;
    let mut checked = 0;
    for block in blocks()
        .into_iter()
        .filter(|b| b.file == "docs/controllers.md" && b.lang == "toml")
    {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("scenario.toml");
        std::fs::write(&file, format!("{}{}", &base[..cut], block.text)).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_pkm"))
            .args(["scenario", "check"])
            .arg(&file)
            .args(["--no-trial", "--duration", "0.1"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "docs/controllers.md:{}: the block is not a valid set of controllers:\n{}",
            block.line,
            String::from_utf8_lossy(&out.stderr)
        );
        checked += 1;
    }
    assert!(checked >= 2, "{checked} TOML blocks in docs/controllers.md");
}

/// docs/model.md's robot file is what `pkm robot show veloce` prints.
#[test]
fn the_documented_robot_file_is_pkm_robot_show() {
    let robot: Vec<Block> = blocks()
        .into_iter()
        .filter(|b| b.file == "docs/model.md" && b.lang == "toml" && b.text.starts_with("name = \"veloce\""))
        .collect();
    assert_eq!(robot.len(), 1, "docs/model.md shows Veloce's robot file once");
    let out = Command::new(env!("CARGO_BIN_EXE_pkm"))
        .args(["robot", "show", "veloce"])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(
        robot[0].text.trim_end(),
        String::from_utf8_lossy(&out.stdout).trim_end(),
        "docs/model.md:{}: the robot file differs from `pkm robot show veloce`",
        robot[0].line
    );
}

/// Every code block has a language this test or the Python tests know what to do with.
#[test]
fn every_code_block_is_accounted_for() {
    for b in blocks() {
        assert!(
            matches!(
                b.lang.as_str(),
                "sh" | "bash" | "python" | "toml" | "text" | "" | "rust" | "c" | "cpp" | "yaml"
            ),
            "{}:{}: a ```{} block: say in crates/pkm-cli/tests/docs.rs whether and how it is run",
            b.file,
            b.line,
            b.lang
        );
    }
}

/// The files a clone does not have, by the strings that would name them. Built at run time so
/// that this file does not name them itself.
fn outside_names() -> [String; 3] {
    [
        ["shared", "/spec"].concat(),
        ["shared", "/reference"].concat(),
        ["spec", " §"].concat(),
    ]
}

/// Files that still cite the outside names, with what must happen to them. Each entry must
/// still cite one (so a fixed file leaves the list).
const STILL_CITING: &[&str] = &[];

/// No file of the repository (outside `.git` and the build, run and environment directories)
/// mentions the specification or the paper by a path a clone does not have, or by section of a
/// specification the repository does not hold: docs/paper.md holds what a user needs of them.
#[test]
fn nothing_points_outside_the_repository() {
    let root = repo();
    let names = outside_names();
    let mut hits = Vec::new();
    let mut still = BTreeMap::new();
    let mut scanned = 0;
    let mut stack = vec![root.clone()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let e = e.unwrap();
            let p = e.path();
            let name = e.file_name().to_string_lossy().to_string();
            let ft = e.file_type().unwrap();
            if ft.is_dir() {
                if !matches!(
                    name.as_str(),
                    ".git" | "target" | "runs" | ".venv" | "venv" | "node_modules" | "__pycache__"
                ) {
                    stack.push(p);
                }
                continue;
            }
            if !ft.is_file() {
                continue;
            }
            let Ok(text) = std::fs::read_to_string(&p) else {
                continue;
            };
            scanned += 1;
            let rel = p.strip_prefix(&root).unwrap().display().to_string();
            for (i, line) in text.lines().enumerate() {
                if let Some(n) = names.iter().find(|n| line.contains(n.as_str())) {
                    if STILL_CITING.contains(&rel.as_str()) {
                        *still.entry(rel.clone()).or_insert(0) += 1;
                    } else {
                        hits.push(format!("{rel}:{}: `{n}` in: {}", i + 1, line.trim()));
                    }
                }
            }
        }
    }
    assert!(scanned > 100, "only {scanned} files scanned under {}", root.display());
    for f in STILL_CITING {
        assert!(
            still.contains_key(*f),
            "{f} no longer cites a file outside the repository: remove it from STILL_CITING"
        );
    }
    assert!(
        hits.is_empty(),
        "files that point outside the repository (cite docs/paper.md or docs/ instead):\n{}",
        hits.join("\n")
    );
}

/// `pkm -h`'s summary says what every command is for: each command of its list has a word of
/// the summary (a new command must be added to the summary and to this table).
#[test]
fn the_help_summary_names_every_command() {
    const WORDS: &[(&str, &str)] = &[
        ("reproduce", "reproduce"),
        ("simulate", "simulate"),
        ("scenario", "scenario"),
        ("robot", "robot"),
        ("model", "model"),
        ("plant", "plant"),
        ("rt", "real-time loop"),
        ("identify", "identify"),
        ("sweep", "sweep"),
        ("tune", "tune"),
        ("export", "export FMUs"),
        ("hw", "EtherCAT drives"),
        ("log", "recordings"),
        ("help", ""),
    ];
    let out = Command::new(env!("CARGO_BIN_EXE_pkm")).arg("-h").output().unwrap();
    assert!(out.status.success());
    let help = String::from_utf8_lossy(&out.stdout);
    let summary = help.lines().next().unwrap();
    let commands: Vec<&str> = help
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert!(commands.len() >= 10, "{help}");
    for c in commands {
        let word = WORDS
            .iter()
            .find(|(name, _)| *name == c)
            .unwrap_or_else(|| panic!("`pkm {c}` is new: name it in the summary (main.rs) and here"))
            .1;
        assert!(
            summary.contains(word),
            "`pkm -h`'s summary does not mention {c} ({word:?}): {summary}"
        );
    }
}
