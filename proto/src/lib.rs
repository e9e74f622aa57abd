//! The corridor.v1 API contract.
//!
//! The `.proto` files in `proto/corridor/v1/` are the single source of truth
//! for every message that crosses a process boundary: node → server uplink,
//! world-state queries, occupancy, fleet status, and the recorded sensor data
//! of MCAP files. This crate only generates code from them; it holds no logic
//! beyond small, contract-level helpers ([`convert`]: how the algorithm
//! types map onto the wire).
//!
//! Conventions (see `common.proto`): instants are `int64` nanoseconds since
//! the Unix epoch (`*_unix_ns`), durations `int64` nanoseconds (`*_ns`),
//! positions in the REP-105 `map` frame, SI units named in every field.

pub mod convert;

/// Generated messages and gRPC stubs of package `corridor.v1`.
#[allow(
    missing_docs,
    unreachable_pub,
    clippy::all,
    clippy::pedantic,
    missing_debug_implementations
)]
pub mod v1 {
    tonic::include_proto!("corridor.v1");
}

/// The encoded `google.protobuf.FileDescriptorSet` of every corridor.v1 file
/// and its imports, with source info (comments). Serve it with
/// `tonic_reflection`; embed it as the protobuf schema of MCAP channels.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/corridor_descriptor.bin"));

/// The protobuf package of this contract.
pub const PACKAGE: &str = "corridor.v1";

/// Revision of the ingest protocol described by this contract
/// (`Hello.protocol_version`).
pub const PROTOCOL_VERSION: u32 = 1;

/// Fully-qualified names of the gRPC services this contract defines. The
/// server also serves the standard `grpc.health.v1.Health` and reflection.
pub const SERVICES: [&str; 4] = [
    "corridor.v1.EdgeIngest",
    "corridor.v1.WorldState",
    "corridor.v1.Occupancy",
    "corridor.v1.Fleet",
];

/// Decodes [`FILE_DESCRIPTOR_SET`].
///
/// # Panics
/// Never in practice: the bytes are produced by this crate's build script
/// and checked by its tests.
#[must_use]
pub fn file_descriptor_set() -> prost_types::FileDescriptorSet {
    use prost::Message as _;
    prost_types::FileDescriptorSet::decode(FILE_DESCRIPTOR_SET)
        .expect("the embedded descriptor set is produced by build.rs and always decodes")
}

/// One gRPC method of the contract.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MethodInfo {
    pub name: String,
    pub client_streaming: bool,
    pub server_streaming: bool,
}

/// One gRPC service of the contract, with its methods in declaration order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceInfo {
    /// Fully-qualified, e.g. `corridor.v1.WorldState`.
    pub name: String,
    pub methods: Vec<MethodInfo>,
}

/// The services of package `corridor.v1`, read from the descriptor set.
#[must_use]
pub fn services() -> Vec<ServiceInfo> {
    let fds = file_descriptor_set();
    let mut out = Vec::new();
    for file in fds.file.iter().filter(|f| f.package() == PACKAGE) {
        for svc in &file.service {
            let methods = svc
                .method
                .iter()
                .map(|m| MethodInfo {
                    name: m.name().to_owned(),
                    client_streaming: m.client_streaming(),
                    server_streaming: m.server_streaming(),
                })
                .collect();
            out.push(ServiceInfo {
                name: format!("{PACKAGE}.{}", svc.name()),
                methods,
            });
        }
    }
    out
}
