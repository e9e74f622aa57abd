//! End-to-end tests of the `corridor` binary's command line.

use std::process::Command;

fn corridor() -> Command {
    Command::new(env!("CARGO_BIN_EXE_corridor"))
}

#[test]
fn api_lists_every_service_of_the_contract() {
    let out = corridor().arg("api").output().expect("runs");
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8(out.stdout).expect("utf-8");
    for svc in corridor_proto::SERVICES {
        assert!(text.contains(svc), "{svc} missing from:\n{text}");
    }
    assert!(text.contains("Stream") && text.contains("bidirectional stream"));
    assert!(text.contains("Subscribe") && text.contains("server stream"));
}

#[test]
fn unknown_subcommand_is_a_usage_error() {
    let out = corridor().arg("no-such-command").output().expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unrecognized subcommand"));
}
