//! The `corridor` package: the CLI binary (`src/main.rs`, its subcommands in
//! `src/cli/`) and what it runs that spans several crates — the live
//! [`demo`] (server + edge agents) and [`watch`], the Rust example client of
//! the world state.

pub mod demo;
pub mod watch;
