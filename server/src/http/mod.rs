//! REST API, Prometheus `/metrics` and the live dashboard, served by axum
//! from the same process as gRPC on their own port (`server.http_addr`).
//!
//! Every REST query goes through the gRPC service's own method (the same
//! validation, the same answers) and turns its message into the JSON body
//! of [`dto`]; a refused query answers `{"code", "grpc_code", "message"}`
//! with the HTTP status that gRPC-Gateway uses for that code. The OpenAPI 3
//! document is derived from the handlers and bodies by utoipa.

pub mod dto;
pub mod query;

use std::convert::Infallible;
use std::sync::Arc;

use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use corridor_proto::v1;
use corridor_proto::v1::fleet_server::Fleet as _;
use corridor_proto::v1::occupancy_server::Occupancy as _;
use corridor_proto::v1::world_state_server::WorldState as _;
use tokio_stream::StreamExt as _;
use utoipa::OpenApi;

use crate::Shared;
use crate::services::{FleetService, OccupancyService, World};
pub use query::{HistoryQuery, OccupancyQuery, WorldQuery};

/// A refused request: the gRPC status, as JSON.
#[derive(Debug)]
pub struct ApiError(tonic::Status);

impl From<tonic::Status> for ApiError {
    fn from(s: tonic::Status) -> Self {
        Self(s)
    }
}

impl ApiError {
    fn invalid(message: impl Into<String>) -> Self {
        Self(tonic::Status::invalid_argument(message))
    }
}

impl From<QueryRejection> for ApiError {
    fn from(r: QueryRejection) -> Self {
        Self::invalid(r.body_text())
    }
}

impl From<PathRejection> for ApiError {
    fn from(r: PathRejection) -> Self {
        Self::invalid(r.body_text())
    }
}

/// The HTTP status gRPC-Gateway gives each gRPC code.
#[must_use]
pub fn http_status(code: tonic::Code) -> StatusCode {
    use tonic::Code as C;
    match code {
        C::Ok => StatusCode::OK,
        C::Cancelled => StatusCode::from_u16(499).unwrap_or(StatusCode::BAD_REQUEST),
        C::InvalidArgument | C::FailedPrecondition | C::OutOfRange => StatusCode::BAD_REQUEST,
        C::DeadlineExceeded => StatusCode::GATEWAY_TIMEOUT,
        C::NotFound => StatusCode::NOT_FOUND,
        C::AlreadyExists | C::Aborted => StatusCode::CONFLICT,
        C::PermissionDenied => StatusCode::FORBIDDEN,
        C::Unauthenticated => StatusCode::UNAUTHORIZED,
        C::ResourceExhausted => StatusCode::TOO_MANY_REQUESTS,
        C::Unimplemented => StatusCode::NOT_IMPLEMENTED,
        C::Unavailable => StatusCode::SERVICE_UNAVAILABLE,
        C::Unknown | C::Internal | C::DataLoss => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

/// `INVALID_ARGUMENT`, `NOT_FOUND`, ...
fn code_name(code: tonic::Code) -> String {
    // tonic's Debug is CamelCase ("InvalidArgument"): the gRPC spelling is
    // upper snake case.
    let mut out = String::new();
    for (i, ch) in format!("{code:?}").chars().enumerate() {
        if ch.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(ch.to_ascii_uppercase());
    }
    out
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let code = self.0.code();
        let body = dto::ErrorBody {
            code: code_name(code),
            grpc_code: code as i32,
            message: self.0.message().to_owned(),
        };
        (http_status(code), Json(body)).into_response()
    }
}

type Api<T> = Result<Json<T>, ApiError>;

/// A gRPC request carrying the HTTP caller's credentials: the
/// `Authorization` header, or `access_token` from the query (EventSource
/// cannot send headers).
fn grpc<T>(message: T, headers: &HeaderMap, access_token: Option<&str>) -> tonic::Request<T> {
    let mut headers = headers.clone();
    if let Some(t) = access_token
        && !headers.contains_key(header::AUTHORIZATION)
        && let Ok(v) = HeaderValue::from_str(&format!("Bearer {t}"))
    {
        headers.insert(header::AUTHORIZATION, v);
    }
    let mut req = tonic::Request::new(message);
    *req.metadata_mut() = tonic::metadata::MetadataMap::from_headers(headers);
    req
}

/// The world predicted to now (or the instant asked for), filtered.
#[utoipa::path(
    get, path = "/api/v1/world", tag = "world",
    params(WorldQuery),
    responses(
        (status = 200, description = "The world at the requested instant", body = dto::World),
        (status = 400, description = "A bad filter or instant", body = dto::ErrorBody),
    )
)]
async fn world(
    State(shared): State<Arc<Shared>>,
    headers: HeaderMap,
    q: Result<Query<WorldQuery>, QueryRejection>,
) -> Api<dto::World> {
    let Query(q) = q?;
    let req = q.to_request()?;
    let snap = World { shared }
        .get_snapshot(grpc(req, &headers, q.access_token.as_deref()))
        .await?
        .into_inner();
    Ok(Json(snap.into()))
}

/// The world as a stream of server-sent events, one `snapshot` event per
/// fusion cycle at most `rate_hz` (latest wins: a slow reader skips
/// snapshots, it never delays fusion).
#[utoipa::path(
    get, path = "/api/v1/world/stream", tag = "world",
    params(WorldQuery),
    responses(
        (status = 200, description = "text/event-stream of `snapshot` events whose data is a World", content_type = "text/event-stream", body = dto::World),
        (status = 400, description = "A bad filter or rate", body = dto::ErrorBody),
    )
)]
async fn world_stream(
    State(shared): State<Arc<Shared>>,
    headers: HeaderMap,
    q: Result<Query<WorldQuery>, QueryRejection>,
) -> Result<impl IntoResponse, ApiError> {
    let Query(q) = q?;
    let req = q.to_subscribe()?;
    let stream = World { shared }
        .subscribe(grpc(req, &headers, q.access_token.as_deref()))
        .await?
        .into_inner();
    let events = stream.map(|snap| -> Result<Event, Infallible> {
        Ok(match snap {
            Ok(s) => Event::default()
                .event("snapshot")
                .json_data(dto::World::from(s))
                .unwrap_or_else(|e| Event::default().event("error").data(e.to_string())),
            Err(status) => Event::default().event("error").data(status.message()),
        })
    });
    Ok(Sse::new(events).keep_alive(KeepAlive::default()))
}

/// Every configured node with its state, delay and clock offset.
#[utoipa::path(
    get, path = "/api/v1/nodes", tag = "fleet",
    params(("level" = Option<String>, Query, description = "Only nodes on this level")),
    responses((status = 200, body = dto::Nodes))
)]
async fn nodes(
    State(shared): State<Arc<Shared>>,
    headers: HeaderMap,
    q: Result<Query<query::LevelQuery>, QueryRejection>,
) -> Api<dto::Nodes> {
    let Query(q) = q?;
    let r = FleetService {
        shared: shared.clone(),
    }
    .list_nodes(grpc(
        v1::ListNodesRequest {
            level_name: q.level.unwrap_or_default(),
        },
        &headers,
        None,
    ))
    .await?
    .into_inner();
    Ok(Json(dto::Nodes {
        nodes: r
            .nodes
            .into_iter()
            .map(|s| {
                let id = s
                    .node
                    .as_ref()
                    .map(|n| n.node_id.clone())
                    .unwrap_or_default();
                dto::Node::from_status(s, coverage_of(&shared, &id))
            })
            .collect(),
        server_unix_ns: r.server_unix_ns,
    }))
}

fn coverage_of(shared: &Shared, node_id: &str) -> f64 {
    shared
        .node_index
        .get(node_id)
        .and_then(|&k| shared.nodes.get(k as usize))
        .map_or(crate::config::DEFAULT_COVERAGE_RADIUS_M, |n| {
            n.entry.coverage_radius_m
        })
}

/// One node.
#[utoipa::path(
    get, path = "/api/v1/nodes/{id}", tag = "fleet",
    params(("id" = String, Path, description = "Node id")),
    responses((status = 200, body = dto::Node), (status = 404, body = dto::ErrorBody))
)]
async fn node(
    State(shared): State<Arc<Shared>>,
    headers: HeaderMap,
    id: Result<Path<String>, PathRejection>,
) -> Api<dto::Node> {
    let Path(id) = id?;
    let s = FleetService {
        shared: shared.clone(),
    }
    .get_node(grpc(
        v1::GetNodeRequest {
            node_id: id.clone(),
        },
        &headers,
        None,
    ))
    .await?
    .into_inner();
    Ok(Json(dto::Node::from_status(s, coverage_of(&shared, &id))))
}

async fn zone_list(
    shared: &Arc<Shared>,
    headers: &HeaderMap,
    level: String,
) -> Result<Vec<dto::Zone>, ApiError> {
    let service = OccupancyService {
        shared: shared.clone(),
    };
    let zones = service
        .list_zones(grpc(
            v1::ListZonesRequest { level_name: level },
            headers,
            None,
        ))
        .await?
        .into_inner()
        .zones;
    let mut out = Vec::with_capacity(zones.len());
    for z in zones {
        let now = service
            .get_occupancy(grpc(
                v1::GetOccupancyRequest {
                    zone_id: z.zone_id.clone(),
                    at_unix_ns: 0,
                },
                headers,
                None,
            ))
            .await?
            .into_inner();
        out.push(dto::Zone {
            id: z.zone_id,
            name: z.name,
            level_name: z.level_name,
            polygon: z
                .polygon
                .map(|p| p.vertices.iter().map(|v| [v.x_m, v.y_m]).collect())
                .unwrap_or_default(),
            capacity: z.capacity,
            occupancy: now.into(),
        });
    }
    Ok(out)
}

/// Every zone with its latest counts.
#[utoipa::path(
    get, path = "/api/v1/zones", tag = "occupancy",
    params(("level" = Option<String>, Query, description = "Only zones on this level")),
    responses((status = 200, body = dto::Zones))
)]
async fn zones(
    State(shared): State<Arc<Shared>>,
    headers: HeaderMap,
    q: Result<Query<query::LevelQuery>, QueryRejection>,
) -> Api<dto::Zones> {
    let Query(q) = q?;
    Ok(Json(dto::Zones {
        zones: zone_list(&shared, &headers, q.level.unwrap_or_default()).await?,
    }))
}

/// A zone's occupancy over a time range, in buckets (count min/mean/max).
#[utoipa::path(
    get, path = "/api/v1/zones/{id}/occupancy", tag = "occupancy",
    params(("id" = String, Path, description = "Zone id"), OccupancyQuery),
    responses(
        (status = 200, body = dto::OccupancySeries),
        (status = 400, body = dto::ErrorBody),
        (status = 404, body = dto::ErrorBody),
    )
)]
async fn zone_occupancy(
    State(shared): State<Arc<Shared>>,
    headers: HeaderMap,
    id: Result<Path<String>, PathRejection>,
    q: Result<Query<OccupancyQuery>, QueryRejection>,
) -> Api<dto::OccupancySeries> {
    let Path(id) = id?;
    let Query(q) = q?;
    let req = q.to_request(id, crate::now_unix_ns())?;
    let (from, to) = (req.from_unix_ns, req.to_unix_ns);
    let s = OccupancyService { shared }
        .query_occupancy(grpc(req, &headers, None))
        .await?
        .into_inner();
    Ok(Json(dto::OccupancySeries::from_proto(s, from, to)))
}

/// A track's stored states over a time range.
#[utoipa::path(
    get, path = "/api/v1/tracks/{id}/history", tag = "world",
    params(("id" = u64, Path, description = "Global track id"), HistoryQuery),
    responses(
        (status = 200, body = dto::TrackHistory),
        (status = 400, body = dto::ErrorBody),
        (status = 404, body = dto::ErrorBody),
    )
)]
async fn track_history(
    State(shared): State<Arc<Shared>>,
    headers: HeaderMap,
    id: Result<Path<u64>, PathRejection>,
    q: Result<Query<HistoryQuery>, QueryRejection>,
) -> Api<dto::TrackHistory> {
    let Path(id) = id?;
    let Query(q) = q?;
    let req = q.to_request(id, crate::now_unix_ns())?;
    let h = World { shared }
        .get_track_history(grpc(req, &headers, None))
        .await?
        .into_inner();
    Ok(Json(h.into()))
}

/// The floor plan: levels, walls, nodes with their coverage, zones.
#[utoipa::path(
    get, path = "/api/v1/site", tag = "fleet",
    responses((status = 200, body = dto::Site))
)]
async fn site(State(shared): State<Arc<Shared>>, headers: HeaderMap) -> Api<dto::Site> {
    let config = &shared.config;
    let zones = zone_list(&shared, &headers, String::new()).await?;
    Ok(Json(dto::Site {
        level_name: config.server.level_name.clone(),
        levels: shared.level_names.clone(),
        walls: config
            .walls
            .iter()
            .map(|w| dto::Wall {
                from: w.from,
                to: w.to,
                level_name: config.level_of(w.level.as_ref()).to_owned(),
            })
            .collect(),
        nodes: shared
            .nodes
            .iter()
            .map(|n| dto::SiteNode {
                id: n.entry.id.clone(),
                level_name: n.level_name.clone(),
                pose: dto::Pose {
                    x_m: n.entry.pose.x_m,
                    y_m: n.entry.pose.y_m,
                    yaw_rad: n.entry.pose.yaw_rad,
                },
                coverage_radius_m: n.entry.coverage_radius_m,
            })
            .collect(),
        zones,
        fusion_hz: config.server.fusion_hz,
    }))
}

/// Liveness: the process serves HTTP.
#[utoipa::path(get, path = "/healthz", tag = "health", responses((status = 200, body = dto::Health)))]
async fn healthz(State(shared): State<Arc<Shared>>) -> Json<dto::Health> {
    Json(dto::Health {
        status: "ok".into(),
        fusion_cycle: shared.world.borrow().cycle,
        storage_writer: shared.store.is_open(),
        storage_error: shared.store.failing(),
    })
}

/// Readiness: fusion has run a cycle and the storage writer runs.
#[utoipa::path(
    get, path = "/readyz", tag = "health",
    responses(
        (status = 200, description = "Ready", body = dto::Health),
        (status = 503, description = "Not ready (yet): `status` says why", body = dto::Health),
    )
)]
async fn readyz(State(shared): State<Arc<Shared>>) -> (StatusCode, Json<dto::Health>) {
    let cycle = shared.world.borrow().cycle;
    let writer = shared.store.is_open();
    let (code, status) = match (cycle > 0, writer) {
        (true, true) => (StatusCode::OK, "ok"),
        (false, true) => (
            StatusCode::SERVICE_UNAVAILABLE,
            "starting: no fusion cycle yet",
        ),
        (_, false) => (
            StatusCode::SERVICE_UNAVAILABLE,
            "unavailable: the storage writer stopped",
        ),
    };
    (
        code,
        Json(dto::Health {
            status: status.into(),
            fusion_cycle: cycle,
            storage_writer: writer,
            storage_error: shared.store.failing(),
        }),
    )
}

/// Prometheus text exposition (format 0.0.4).
#[utoipa::path(
    get, path = "/metrics", tag = "health",
    responses((status = 200, description = "Prometheus text format", content_type = "text/plain", body = String))
)]
async fn metrics(
    State(shared): State<Arc<Shared>>,
    headers: HeaderMap,
) -> Result<impl IntoResponse, ApiError> {
    shared.auth.authorize(
        &tonic::metadata::MetadataMap::from_headers(headers),
        crate::auth::Access::Operator,
    )?;
    Ok((
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
        )],
        crate::metrics::render(&shared),
    ))
}

/// The OpenAPI document of this API.
#[derive(Debug, OpenApi)]
#[openapi(
    info(
        title = "corridor REST API",
        description = "The fused world state, sensor nodes and zone occupancy of a corridor center server. \
            The same data as the gRPC API (corridor.v1); instants are Unix nanoseconds on the server clock, \
            lengths metres, the frame is `map`.",
    ),
    paths(world, world_stream, nodes, node, zones, zone_occupancy, track_history, site, healthz, readyz, metrics),
    tags(
        (name = "world", description = "Fused objects: snapshot, live stream, stored history"),
        (name = "fleet", description = "Sensor nodes and the floor plan"),
        (name = "occupancy", description = "Zones and their occupancy over time"),
        (name = "health", description = "Liveness, readiness, Prometheus metrics"),
    )
)]
pub struct ApiDoc;

async fn openapi() -> impl IntoResponse {
    let mut doc = ApiDoc::openapi();
    doc.info.version = env!("CARGO_PKG_VERSION").to_owned();
    Json(doc)
}

/// Static files of the dashboard, embedded in the binary.
const INDEX_HTML: &str = include_str!("../../assets/dashboard/index.html");
const APP_JS: &str = include_str!("../../assets/dashboard/app.js");
const STYLE_CSS: &str = include_str!("../../assets/dashboard/style.css");

fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, HeaderValue::from_static(content_type)),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-cache")),
        ],
        body,
    )
        .into_response()
}

async fn not_found() -> ApiError {
    ApiError(tonic::Status::not_found(
        "no such endpoint; the API is described at /api/v1/openapi.json",
    ))
}

/// The whole HTTP side.
pub fn router(shared: Arc<Shared>) -> Router {
    Router::new()
        .route(
            "/",
            get(|| async { asset("text/html; charset=utf-8", INDEX_HTML) }),
        )
        .route(
            "/assets/app.js",
            get(|| async { asset("text/javascript; charset=utf-8", APP_JS) }),
        )
        .route(
            "/assets/style.css",
            get(|| async { asset("text/css; charset=utf-8", STYLE_CSS) }),
        )
        .route("/api/v1/openapi.json", get(openapi))
        .route("/api/v1/world", get(world))
        .route("/api/v1/world/stream", get(world_stream))
        .route("/api/v1/nodes", get(nodes))
        .route("/api/v1/nodes/{id}", get(node))
        .route("/api/v1/zones", get(zones))
        .route("/api/v1/zones/{id}/occupancy", get(zone_occupancy))
        .route("/api/v1/tracks/{id}/history", get(track_history))
        .route("/api/v1/site", get(site))
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .fallback(not_found)
        .with_state(shared)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_spelled_as_grpc_spells_them() {
        assert_eq!(code_name(tonic::Code::InvalidArgument), "INVALID_ARGUMENT");
        assert_eq!(code_name(tonic::Code::NotFound), "NOT_FOUND");
        assert_eq!(code_name(tonic::Code::Ok), "OK");
        assert_eq!(http_status(tonic::Code::NotFound), StatusCode::NOT_FOUND);
        assert_eq!(
            http_status(tonic::Code::ResourceExhausted),
            StatusCode::TOO_MANY_REQUESTS
        );
    }

    #[test]
    fn the_openapi_document_names_every_route() {
        let doc = serde_json::to_value(ApiDoc::openapi()).unwrap();
        let paths = doc["paths"].as_object().unwrap();
        for p in [
            "/api/v1/world",
            "/api/v1/world/stream",
            "/api/v1/nodes",
            "/api/v1/nodes/{id}",
            "/api/v1/zones",
            "/api/v1/zones/{id}/occupancy",
            "/api/v1/tracks/{id}/history",
            "/api/v1/site",
            "/healthz",
            "/readyz",
            "/metrics",
        ] {
            assert!(paths.contains_key(p), "{p} missing from the OpenAPI paths");
        }
        assert_eq!(doc["openapi"].as_str().unwrap().chars().next(), Some('3'));
        let schemas = doc["components"]["schemas"].as_object().unwrap();
        for s in [
            "World",
            "WorldObject",
            "Shape",
            "Node",
            "Zone",
            "OccupancySeries",
            "ErrorBody",
        ] {
            assert!(schemas.contains_key(s), "schema {s} missing");
        }
        // Objects are described, not a free-form `object`.
        assert_eq!(
            doc["components"]["schemas"]["World"]["properties"]["objects"]["items"]["$ref"],
            "#/components/schemas/WorldObject"
        );
    }
}
