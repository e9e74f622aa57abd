//! The `corridor` package: the CLI binary (`src/main.rs`) and what it runs
//! that spans several crates — the live [`demo`] (server + edge agents).

pub mod demo;
