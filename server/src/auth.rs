//! Who may call what. Nodes prove themselves with their own token in Hello
//! (or `authorization: Bearer`) and may ingest only as their own id;
//! clients carry `authorization: Bearer <token>` (gRPC metadata or the HTTP
//! header) and get what their role allows:
//!
//! | role | may call |
//! |---|---|
//! | `robot` | `WorldState.GetSnapshot`, `WorldState.Subscribe` (REST `/api/v1/world`, `/world/stream`) |
//! | `operator` | everything a robot may, plus track history, `Fleet`, `Occupancy`, `/api/v1/site`, `/metrics` |
//!
//! With no `[[client]]` configured, reads are open (a warning says so at
//! start); with any, every read needs a token. Secrets are kept as SHA-256
//! digests: a configuration may hold `token_sha256` instead of `token`
//! (`corridor token new` prints both), and tokens are compared digest to
//! digest in constant time.

use sha2::{Digest as _, Sha256};
use tonic::Status;
use tonic::metadata::MetadataMap;

/// Shortest token accepted (characters).
pub const MIN_TOKEN_CHARS: usize = 8;

/// A secret as its SHA-256 digest.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Secret([u8; 32]);

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Secret(..)")
    }
}

impl Secret {
    /// The digest of a plain token.
    #[must_use]
    pub fn of(token: &str) -> Self {
        Self(Sha256::digest(token.as_bytes()).into())
    }

    /// A digest written as 64 hex digits.
    ///
    /// # Errors
    /// Not 64 hex digits.
    pub fn from_hex(hex: &str) -> Result<Self, String> {
        let hex = hex.trim();
        if hex.len() != 64 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err("must be 64 hex digits (a SHA-256 digest)".into());
        }
        let mut out = [0_u8; 32];
        for (i, byte) in out.iter_mut().enumerate() {
            *byte = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|e| e.to_string())?;
        }
        Ok(Self(out))
    }

    /// Whether `token` is this secret (constant time over the digests).
    #[must_use]
    pub fn matches(&self, token: &str) -> bool {
        let other = Self::of(token);
        self.0
            .iter()
            .zip(other.0)
            .fold(0_u8, |acc, (a, b)| acc | (a ^ b))
            == 0
    }

    /// 64 hex digits.
    #[must_use]
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// A fresh random token: 32 bytes from the operating system, as hex.
///
/// # Errors
/// When the system's random source cannot be read.
pub fn random_token() -> std::io::Result<String> {
    use std::io::Read as _;
    let mut bytes = [0_u8; 32];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// What a client may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Reads the world state.
    Robot,
    /// Reads everything: world, history, nodes, occupancy, metrics.
    Operator,
}

/// What a call needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// The world state (snapshot, subscription).
    World,
    /// History, fleet, occupancy, the floor plan, metrics.
    Operator,
}

/// One client allowed to read.
#[derive(Debug, Clone)]
pub struct Client {
    pub id: String,
    pub role: Role,
    pub secret: Secret,
}

/// The clients of a server; empty = reads are open.
#[derive(Debug, Default)]
pub struct ClientAuth {
    pub clients: Vec<Client>,
    /// Calls refused: no or an unknown token / a role that does not allow it.
    pub unauthenticated: std::sync::atomic::AtomicU64,
    pub permission_denied: std::sync::atomic::AtomicU64,
}

/// The token of `authorization: Bearer <token>`, if any.
#[must_use]
pub fn bearer(metadata: &MetadataMap) -> Option<String> {
    metadata
        .get("authorization")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| {
            v.strip_prefix("Bearer ")
                .or_else(|| v.strip_prefix("bearer "))
        })
        .map(|t| t.trim().to_owned())
}

impl ClientAuth {
    /// Whether reads need a token.
    #[must_use]
    pub fn required(&self) -> bool {
        !self.clients.is_empty()
    }

    /// Checks a call's token against what it needs; the client's id when
    /// tokens are required.
    ///
    /// # Errors
    /// UNAUTHENTICATED without a known token, PERMISSION_DENIED when the
    /// client's role does not allow the call.
    pub fn authorize(&self, metadata: &MetadataMap, need: Access) -> Result<Option<&str>, Status> {
        if !self.required() {
            return Ok(None);
        }
        let count = |c: &std::sync::atomic::AtomicU64| {
            c.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        };
        let Some(token) = bearer(metadata) else {
            count(&self.unauthenticated);
            return Err(Status::unauthenticated(
                "this server needs a client token: `authorization: Bearer <token>`",
            ));
        };
        let Some(client) = self.clients.iter().find(|c| c.secret.matches(&token)) else {
            count(&self.unauthenticated);
            return Err(Status::unauthenticated("unknown client token"));
        };
        match (client.role, need) {
            (Role::Operator, _) | (Role::Robot, Access::World) => Ok(Some(client.id.as_str())),
            (Role::Robot, Access::Operator) => {
                count(&self.permission_denied);
                Err(Status::permission_denied(format!(
                    "client `{}` is a robot: it may read the world state only, not history, nodes, occupancy or metrics",
                    client.id
                )))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metadata(token: Option<&str>) -> MetadataMap {
        let mut m = MetadataMap::new();
        if let Some(t) = token {
            m.insert("authorization", format!("Bearer {t}").parse().unwrap());
        }
        m
    }

    #[test]
    fn digests_round_trip_and_match_only_their_token() {
        let s = Secret::of("robot-token-1");
        assert!(s.matches("robot-token-1"));
        assert!(!s.matches("robot-token-2"));
        assert!(!s.matches(""));
        assert_eq!(Secret::from_hex(&s.to_hex()).unwrap(), s);
        // sha256("abc"), the FIPS 180-2 example
        assert_eq!(
            Secret::of("abc").to_hex(),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert!(Secret::from_hex("abc").is_err());
        assert!(Secret::from_hex(&"g".repeat(64)).is_err());
        assert_eq!(format!("{s:?}"), "Secret(..)", "never printed");
        let t = random_token().unwrap();
        assert_eq!(t.len(), 64);
        assert_ne!(t, random_token().unwrap());
    }

    #[test]
    fn roles_decide() {
        let auth = ClientAuth {
            clients: vec![
                Client {
                    id: "bed-12".into(),
                    role: Role::Robot,
                    secret: Secret::of("robot-secret"),
                },
                Client {
                    id: "ops".into(),
                    role: Role::Operator,
                    secret: Secret::of("operator-secret"),
                },
            ],
            ..ClientAuth::default()
        };
        let code = |t: Option<&str>, a| auth.authorize(&metadata(t), a).map_err(|s| s.code());
        assert_eq!(
            code(Some("robot-secret"), Access::World),
            Ok(Some("bed-12"))
        );
        assert_eq!(
            code(Some("robot-secret"), Access::Operator),
            Err(tonic::Code::PermissionDenied)
        );
        assert_eq!(
            code(Some("operator-secret"), Access::Operator),
            Ok(Some("ops"))
        );
        assert_eq!(
            code(Some("operator-secret"), Access::World),
            Ok(Some("ops"))
        );
        assert_eq!(
            code(Some("guess"), Access::World),
            Err(tonic::Code::Unauthenticated)
        );
        assert_eq!(code(None, Access::World), Err(tonic::Code::Unauthenticated));
        use std::sync::atomic::Ordering::Relaxed;
        assert_eq!(auth.unauthenticated.load(Relaxed), 2);
        assert_eq!(auth.permission_denied.load(Relaxed), 1);
        let open = ClientAuth::default();
        assert_eq!(
            open.authorize(&metadata(None), Access::Operator).unwrap(),
            None
        );
    }
}
