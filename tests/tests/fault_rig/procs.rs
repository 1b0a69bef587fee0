//! The live system's processes as the fault tests start, kill and restart
//! them: each with its command line kept, so a restart is the same start,
//! and its log appended to across restarts.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// One of the simulator, the bridge or the planner.
pub struct Proc {
    pub name: &'static str,
    program: PathBuf,
    args: Vec<String>,
    log: PathBuf,
    child: Option<Child>,
    /// How many times it was started.
    pub starts: u32,
}

impl Proc {
    /// A process not started yet: `program ARGS`, logging to `log`.
    pub fn new(name: &'static str, program: PathBuf, args: Vec<String>, log: PathBuf) -> Self {
        Proc {
            name,
            program,
            args,
            log,
            child: None,
            starts: 0,
        }
    }

    /// Starts it (again), appending to its log.
    pub fn start(&mut self) {
        assert!(self.child.is_none(), "{} already running", self.name);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .unwrap_or_else(|e| panic!("{}: {e}", self.log.display()));
        let child = Command::new(&self.program)
            .args(&self.args)
            .stdin(Stdio::null())
            .stdout(file.try_clone().unwrap())
            .stderr(file)
            .env("RUST_LOG", "info")
            .env("NO_COLOR", "1")
            .env_remove("CARGO")
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", self.name));
        self.child = Some(child);
        self.starts += 1;
    }

    /// `Some(how)` when it was started and exited on its own.
    pub fn exited(&mut self) -> Option<String> {
        let c = self.child.as_mut()?;
        match c.try_wait() {
            Ok(Some(st)) => Some(format!("{} exited on its own: {st}", self.name)),
            _ => None,
        }
    }

    /// SIGKILL: the fault. Nothing of its own clean-up runs.
    pub fn kill9(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// SIGTERM, SIGKILL after 5 s; whether it stopped on SIGTERM.
    pub fn stop(&mut self) -> bool {
        let Some(mut c) = self.child.take() else {
            return true;
        };
        if matches!(c.try_wait(), Ok(Some(_))) {
            return true;
        }
        let _ = Command::new("kill")
            .args(["-TERM", &c.id().to_string()])
            .stderr(Stdio::null())
            .status();
        let until = Instant::now() + Duration::from_secs(5);
        while Instant::now() < until {
            if let Ok(Some(_)) = c.try_wait() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = c.kill();
        let _ = c.wait();
        false
    }

    /// Its log so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.stop();
    }
}

/// A workspace binary beside this test executable (`target/<profile>/`).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<test>");
    let p = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        p.exists(),
        "{} not built: `cargo build --release -p simulator -p bridge -p planner` first \
         (or run the tests with `cargo test --workspace`)",
        p.display()
    );
    p
}

/// Whether `droneport-sim --help` lists `flag` (options being added by
/// other changes: the tests fall back or say why they cannot run).
pub fn sim_has(flag: &str) -> bool {
    let out = Command::new(bin("droneport-sim"))
        .arg("--help")
        .output()
        .expect("droneport-sim --help");
    String::from_utf8_lossy(&out.stdout).contains(flag)
}

/// A vehicle base port and a station base port with `span` free UDP ports
/// from each, distinct for every rig of this process (`slot`) and, by the
/// pid, from other test processes.
pub fn free_ports(slot: u32, n_uav: usize, n_station: usize) -> (u16, u16) {
    const STRIDE: u32 = 20;
    let span = (n_uav + n_station) as u32;
    assert!(span <= STRIDE, "{span} vehicles and stations");
    let mut k = (std::process::id() * 31 + slot * 7) % 1000;
    for _ in 0..50 {
        let base = 30000 + k * STRIDE;
        let free =
            (0..span).all(|i| std::net::UdpSocket::bind(("127.0.0.1", (base + i) as u16)).is_ok());
        if free {
            return (base as u16, (base + n_uav as u32) as u16);
        }
        k = (k + 37) % 1000;
    }
    panic!("no {span} free UDP ports on 127.0.0.1");
}
