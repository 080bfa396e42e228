//! Starting and stopping the real `planner-service` binary for cross-process tests: unique
//! service names and scratch directories per test (tests run in parallel), clean-up on drop.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// A binary of this workspace, built next to the test executable (`cargo test --workspace`
/// builds the binaries of `service`, `client`, `cli` and `learner`: each has integration tests).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    let dir = exe.parent().and_then(Path::parent).map(Path::to_path_buf).unwrap_or_default();
    let path = dir.join(name);
    assert!(path.exists(), "{} is not built: run `cargo test --workspace` (it builds the binaries)", path.display());
    path
}

/// A name no other test (or run) uses.
pub fn unique(test: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("t-{test}-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

/// A scratch directory, removed on drop.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(name);
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap_or_default();
        Scratch(d)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A running `planner-service`.
pub struct Service {
    pub name: String,
    pub child: Child,
    pub stderr: PathBuf,
    args: Vec<String>,
}

impl Service {
    /// Starts the service under `name` with `args` and waits (up to 30 s) until its ports exist.
    pub fn start(name: &str, args: &[&str], stderr: &Path) -> Self {
        let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        let child = spawn(name, &args, stderr);
        Service { name: name.to_string(), child, stderr: stderr.to_path_buf(), args }
    }

    /// Starts it again with the same arguments (after a stop or a kill).
    pub fn restart(&mut self) {
        self.child = spawn(&self.name, &self.args, &self.stderr);
    }

    /// SIGTERM, then waits for the exit.
    pub fn terminate(&mut self) -> ExitStatus {
        self.signal("TERM");
        self.child.wait().unwrap_or_else(|e| panic!("wait: {e}"))
    }

    /// SIGKILL, and reaps it (an unreaped child is never seen as dead).
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Stops it for good: SIGTERM and up to 10 s for a clean exit, else SIGKILL; then removes
    /// whatever a killed node left in shared memory.
    fn stop(&mut self) {
        if self.child.try_wait().ok().flatten().is_some() {
            return;
        }
        self.signal("TERM");
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if self.child.try_wait().ok().flatten().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.kill9();
    }

    pub fn signal(&self, sig: &str) {
        let status = Command::new("kill").arg(format!("-{sig}")).arg(self.child.id().to_string()).status();
        assert!(status.is_ok_and(|s| s.success()), "kill -{sig}");
    }

    /// What the service wrote to stderr so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }
}

fn spawn(name: &str, args: &[String], stderr: &Path) -> Child {
    let err = std::fs::OpenOptions::new().create(true).append(true).open(stderr).unwrap_or_else(|e| panic!("{e}"));
    let mut child = Command::new(bin("planner-service"))
        .arg("--name")
        .arg(name)
        // A killed test run leaves no service behind (each starts on a test's own thread,
        // which outlives it).
        .arg(format!("--exit-with-parent={}", std::process::id()))
        .args(args)
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(err)
        .spawn()
        .unwrap_or_else(|e| panic!("starting planner-service: {e}"));
    let stdout = child.stdout.take().unwrap_or_else(|| panic!("no stdout"));
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut lines = BufReader::new(stdout).lines();
    loop {
        match lines.next() {
            Some(Ok(l)) if l.starts_with("planner-service ready") => break,
            Some(Ok(_)) => {}
            _ => panic!(
                "planner-service exited before it was ready: {}",
                std::fs::read_to_string(stderr).unwrap_or_default()
            ),
        }
        assert!(Instant::now() < deadline, "planner-service not ready in 30 s");
    }
    child
}

impl Drop for Service {
    fn drop(&mut self) {
        self.stop();
        clean_up_dead_nodes();
    }
}

/// Removes what killed nodes (of any test) left in shared memory.
pub fn clean_up_dead_nodes() {
    if let Ok(node) = transport::node("test-cleaner") {
        transport::clean_up_dead_nodes(&node);
    }
}

/// A plan's JSON without what varies from run to run (wall times and the thread-dependent count
/// of candidates costed in full).
pub fn comparable(mut v: serde_json::Value) -> serde_json::Value {
    if let Some(o) = v.as_object_mut() {
        o.remove("timings");
        o.remove("candidates_costed");
    }
    v
}
