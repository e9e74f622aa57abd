//! Helpers shared by the end-to-end tests.

#![allow(dead_code, unreachable_pub)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `corridor` binary under test.
pub fn corridor() -> Command {
    Command::new(env!("CARGO_BIN_EXE_corridor"))
}

/// Runs `corridor` with `args`, asserting success.
pub fn run_ok(args: &[&std::ffi::OsStr]) -> Output {
    let out = corridor().args(args).output().expect("corridor runs");
    assert!(
        out.status.success(),
        "corridor {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `cmd`, asserting success (its standard error in the message).
pub fn succeeds(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("the command runs");
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The Python of the test tools (`scripts/test` sets `CORRIDOR_PYTHON`). In
/// CI it must be there; elsewhere a cross-check is skipped with a note.
pub fn python() -> Option<PathBuf> {
    match std::env::var_os("CORRIDOR_PYTHON") {
        Some(p) => Some(PathBuf::from(p)),
        None => {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI must run the Python cross-checks: use scripts/test (sets CORRIDOR_PYTHON)"
            );
            eprintln!("CORRIDOR_PYTHON not set: Python cross-check skipped (scripts/test sets it)");
            None
        }
    }
}

/// Runs a script of `scripts/crosscheck/` and parses its JSON output.
pub fn crosscheck(python: &Path, script: &str, args: &[&std::ffi::OsStr]) -> serde_json::Value {
    let out = Command::new(python)
        .arg(repo_root().join("scripts/crosscheck").join(script))
        .args(args)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{script}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON from the script")
}

/// The next line from `lines` that starts with `prefix` (trimmed), within
/// `wait`.
pub fn line_starting(
    lines: &std::sync::mpsc::Receiver<String>,
    prefix: &str,
    wait: std::time::Duration,
) -> String {
    let until = std::time::Instant::now() + wait;
    loop {
        let left = until.saturating_duration_since(std::time::Instant::now());
        match lines.recv_timeout(left) {
            Ok(l) if l.trim_start().starts_with(prefix) => return l.trim().to_owned(),
            Ok(_) => {}
            Err(e) => panic!("no line starting with `{prefix}` in {wait:?}: {e}"),
        }
    }
}

/// A `corridor demo` process on free ports, its stdout lines forwarded.
pub struct Demo {
    pub child: std::process::Child,
    pub lines: std::sync::mpsc::Receiver<String>,
    pub grpc_addr: String,
    pub http_addr: String,
    /// The run's client tokens (the demo makes fresh ones).
    pub operator_token: String,
    pub robot_token: String,
}

impl Demo {
    /// Starts the demo with `args` added; waits for its addresses.
    pub fn start(data_dir: &Path, args: &[&str]) -> Self {
        let mut child = corridor()
            .args([
                "demo",
                "--grpc-addr",
                "127.0.0.1:0",
                "--http-addr",
                "127.0.0.1:0",
            ])
            .arg("--data-dir")
            .arg(data_dir)
            .args(args)
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("the demo starts");
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            use std::io::BufRead as _;
            for l in std::io::BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
            {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        let wait = std::time::Duration::from_secs(120);
        let grpc = line_starting(&lines, "gRPC", wait);
        let grpc_addr = grpc
            .split_whitespace()
            .nth(1)
            .unwrap()
            .trim_start_matches("http://")
            .to_owned();
        let http = line_starting(&lines, "dashboard", wait);
        let (http_addr, operator_token) = http
            .split_whitespace()
            .nth(1)
            .unwrap()
            .trim_start_matches("http://")
            .split_once("/#token=")
            .expect("the dashboard address carries the operator token");
        let tokens = line_starting(&lines, "tokens", wait);
        let words: Vec<&str> = tokens.split_whitespace().collect();
        assert_eq!(words[1], "operator", "{tokens}");
        assert_eq!(words[2], operator_token, "{tokens}");
        assert_eq!(words[4], "robot", "{tokens}");
        Self {
            child,
            lines,
            grpc_addr,
            http_addr: http_addr.to_owned(),
            operator_token: operator_token.to_owned(),
            robot_token: words[5].to_owned(),
        }
    }
}

impl Drop for Demo {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// An HTTP/1.1 response: status, lower-cased headers, body.
#[derive(Debug)]
pub struct HttpResponse {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: String,
}

impl HttpResponse {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }

    pub fn json(&self) -> serde_json::Value {
        serde_json::from_str(&self.body).unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.body))
    }
}

/// Sends a request over a fresh connection and reads the whole answer
/// (`Connection: close`; chunked bodies are decoded); with `token`, as
/// `Authorization: Bearer`.
pub fn http_get(addr: &str, path: &str, token: Option<&str>) -> HttpResponse {
    use std::io::{Read as _, Write as _};
    let mut s = std::net::TcpStream::connect(addr).expect("HTTP connects");
    s.set_read_timeout(Some(std::time::Duration::from_secs(10)))
        .unwrap();
    let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\n{auth}Connection: close\r\n\r\n"
    )
    .unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).expect("HTTP response");
    parse_response(&raw)
}

fn parse_response(raw: &[u8]) -> HttpResponse {
    let text = String::from_utf8_lossy(raw);
    let (head, body) = text.split_once("\r\n\r\n").expect("a header block");
    let mut lines = head.lines();
    let status = lines
        .next()
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|c| c.parse().ok())
        .expect("a status line");
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_owned()))
        .collect();
    let chunked = headers
        .iter()
        .any(|(k, v)| k == "transfer-encoding" && v.contains("chunked"));
    let body = if chunked {
        let mut out = String::new();
        let mut rest = body;
        while let Some((size, after)) = rest.split_once("\r\n") {
            let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
            if n == 0 {
                break;
            }
            out.push_str(&after[..n.min(after.len())]);
            rest = after.get(n + 2..).unwrap_or("");
        }
        out
    } else {
        body.to_owned()
    };
    HttpResponse {
        status,
        headers,
        body,
    }
}

/// Where `scripts/test` installed the browser driver (playwright-core), or
/// none outside CI (the browser test is then skipped with a note).
pub fn browser_driver() -> Option<PathBuf> {
    let modules = repo_root().join("tests/browser/node_modules/playwright-core");
    let chromium = std::env::var_os("CORRIDOR_CHROMIUM")
        .map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from);
    if modules.is_dir() && chromium.exists() {
        return Some(repo_root().join("tests/browser"));
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "CI must run the browser test: scripts/test installs playwright-core ({}) and Chromium ({})",
        modules.display(),
        chromium.display()
    );
    eprintln!(
        "playwright-core or Chromium missing: browser test skipped (scripts/test installs both)"
    );
    None
}

/// The token `node-a` has on [`server_with_node_a`].
pub const NODE_A_TOKEN: &str = "token-of-node-a";

/// A server in this process on loopback ports (`127.0.0.1:0`), `node-a`
/// registered with [`NODE_A_TOKEN`], its data under `dir/data`.
pub async fn server_with_node_a(dir: &Path) -> corridor_server::RunningServer {
    let toml = format!(
        "[server]\ngrpc_addr = \"127.0.0.1:0\"\nhttp_addr = \"127.0.0.1:0\"\ndata_dir = \"{}\"\n\n[[node]]\nid = \"node-a\"\ntoken = \"{NODE_A_TOKEN}\"\n",
        dir.join("data").display()
    );
    corridor_server::start(corridor_server::config::ServerConfig::parse(&toml).unwrap())
        .await
        .unwrap()
}

/// The ingest counters of the server's first node (`Fleet.ListNodes`).
pub async fn first_node_counters(addr: &str) -> corridor_proto::v1::IngestCounters {
    use corridor_proto::v1;
    let nodes = v1::fleet_client::FleetClient::connect(addr.to_owned())
        .await
        .unwrap()
        .list_nodes(v1::ListNodesRequest::default())
        .await
        .unwrap()
        .into_inner()
        .nodes;
    nodes[0].counters.unwrap()
}
