//! Query strings of the REST API and their translation into the gRPC
//! requests (which then validate the values as they do for gRPC clients).
//!
//! Instants (`from`, `to`): `now`, a time relative to now (`-15m`, `-1h`,
//! `-90s`), or Unix seconds (`1765700000.5`). Durations (`bucket`): a number
//! with a unit (`500ms`, `60s`, `15m`, `1h`, `1d`) or plain seconds.

use corridor_proto::v1;
use serde::Deserialize;
use utoipa::IntoParams;

use super::ApiError;
use super::dto::{CLASS_NAMES, class_from_name};

/// The span `from` defaults to before `to`.
pub const DEFAULT_OCCUPANCY_SPAN_NS: i64 = 3_600_000_000_000;
/// The bucket of an occupancy query that names none.
pub const DEFAULT_BUCKET_NS: i64 = 60_000_000_000;

/// Filters of `/api/v1/world` and `/api/v1/world/stream`.
#[derive(Debug, Clone, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct WorldQuery {
    /// Classes to keep, comma-separated: `person,bed,robot,unknown` (default all).
    pub class: Option<String>,
    /// Keep objects within a circle: `x_m,y_m,radius_m`.
    pub circle: Option<String>,
    /// Keep objects inside a polygon: `x,y;x,y;x,y[;...]` (metres, map frame).
    pub polygon: Option<String>,
    /// Building level (default: the server's level).
    pub level: Option<String>,
    /// Drop objects whose existence probability is below this.
    pub min_existence: Option<f64>,
    /// Recent positions to include per object (0 to 50).
    pub trail: Option<u32>,
    /// Predict to now plus this many seconds (default 0: now; stream: past each sending).
    pub horizon_s: Option<f64>,
    /// Snapshot only: predict to this instant, Unix nanoseconds (at most ±2 s from now).
    pub at_unix_ns: Option<i64>,
    /// Stream only: at most this many snapshots a second (default: every fusion cycle).
    pub rate_hz: Option<f64>,
    /// The client token, for callers that cannot send `Authorization: Bearer`
    /// (a browser's EventSource). Prefer the header.
    pub access_token: Option<String>,
}

/// `?level=`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LevelQuery {
    pub level: Option<String>,
}

/// Range and bucket of `/api/v1/zones/{id}/occupancy`.
#[derive(Debug, Clone, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct OccupancyQuery {
    /// Start: `now`, `-1h` (relative), or Unix seconds. Default: `to` − 1 h.
    pub from: Option<String>,
    /// End: `now` (default), `-5m`, or Unix seconds.
    pub to: Option<String>,
    /// Bucket width: `60s` (default), `5m`, `1h`, or seconds (at least 1 s).
    pub bucket: Option<String>,
    /// Classes to report, comma-separated (default all).
    pub class: Option<String>,
}

/// Range of `/api/v1/tracks/{id}/history`.
#[derive(Debug, Clone, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct HistoryQuery {
    /// Start: `now`, `-10m`, or Unix seconds (default: the track's start).
    pub from: Option<String>,
    /// End: `now`, `-1m`, or Unix seconds (default: its end).
    pub to: Option<String>,
    /// At most this many samples, evenly thinned (default 10 000, at most 100 000).
    pub max_samples: Option<u32>,
}

fn number(s: &str, what: &str) -> Result<f64, ApiError> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| ApiError::invalid(format!("{what}: `{s}` is not a number")))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ApiError::invalid(format!("{what} is {v}")))
    }
}

fn numbers(s: &str, what: &str) -> Result<Vec<f64>, ApiError> {
    s.split(',').map(|p| number(p, what)).collect()
}

/// `500ms`, `60s`, `15m`, `1h`, `1d` or plain seconds, as nanoseconds.
///
/// # Errors
/// Not a finite, non-negative duration.
pub fn parse_duration_ns(s: &str, what: &str) -> Result<i64, ApiError> {
    let s = s.trim();
    let split = s.find(|c: char| c.is_ascii_alphabetic()).unwrap_or(s.len());
    let (n, unit) = s.split_at(split);
    let scale = match unit {
        "" | "s" => 1e9,
        "ms" => 1e6,
        "m" | "min" => 60e9,
        "h" => 3600e9,
        "d" => 86_400e9,
        _ => {
            return Err(ApiError::invalid(format!(
                "{what}: unit `{unit}` is not one of ms, s, m, h, d"
            )));
        }
    };
    let v = number(n, what)? * scale;
    if !(0.0..=i64::MAX as f64).contains(&v) {
        return Err(ApiError::invalid(format!(
            "{what}: `{s}` is not a duration >= 0"
        )));
    }
    Ok(v as i64)
}

/// `now`, `-15m` (before now) or Unix seconds, as Unix nanoseconds.
///
/// # Errors
/// Anything else.
pub fn parse_instant_ns(s: &str, now_ns: i64, what: &str) -> Result<i64, ApiError> {
    let s = s.trim();
    if s == "now" {
        return Ok(now_ns);
    }
    if let Some(rel) = s
        .strip_prefix('-')
        .filter(|r| r.ends_with(char::is_alphabetic))
    {
        return Ok(now_ns.saturating_sub(parse_duration_ns(rel, what)?));
    }
    let secs = number(s, what)?;
    if !(0.0..9.2e9).contains(&secs) {
        return Err(ApiError::invalid(format!(
            "{what}: {secs} s is not a Unix time (seconds since 1970)"
        )));
    }
    Ok((secs * 1e9) as i64)
}

/// `person,bed` as proto classes.
fn classes(s: Option<&String>) -> Result<Vec<i32>, ApiError> {
    let Some(s) = s.filter(|s| !s.is_empty()) else {
        return Ok(Vec::new());
    };
    s.split(',')
        .map(|name| {
            class_from_name(name.trim())
                .map(|c| c as i32)
                .ok_or_else(|| {
                    ApiError::invalid(format!(
                        "class `{name}` is not one of {}",
                        CLASS_NAMES.join(", ")
                    ))
                })
        })
        .collect()
}

fn filter(
    class: Option<&String>,
    circle: Option<&String>,
    polygon: Option<&String>,
    level: Option<&String>,
    min_existence: Option<f64>,
    trail: Option<u32>,
) -> Result<v1::WorldFilter, ApiError> {
    let region = match (circle, polygon) {
        (Some(_), Some(_)) => {
            return Err(ApiError::invalid("give circle or polygon, not both"));
        }
        (Some(c), None) => {
            let v = numbers(c, "circle")?;
            let [x, y, r] = v[..] else {
                return Err(ApiError::invalid(format!(
                    "circle: `{c}` is not x_m,y_m,radius_m"
                )));
            };
            Some(v1::Region {
                shape: Some(v1::region::Shape::Circle(v1::Circle {
                    center: Some(v1::Point2 { x_m: x, y_m: y }),
                    radius_m: r,
                })),
            })
        }
        (None, Some(p)) => {
            let mut vertices = Vec::new();
            for pair in p.split(';') {
                let v = numbers(pair, "polygon")?;
                let [x, y] = v[..] else {
                    return Err(ApiError::invalid(format!("polygon: `{pair}` is not x,y")));
                };
                vertices.push(v1::Point2 { x_m: x, y_m: y });
            }
            Some(v1::Region {
                shape: Some(v1::region::Shape::Polygon(v1::Polygon { vertices })),
            })
        }
        (None, None) => None,
    };
    Ok(v1::WorldFilter {
        region,
        classes: classes(class)?,
        level_name: level.cloned().unwrap_or_default(),
        min_existence_probability: min_existence.unwrap_or(0.0),
        trail_points: trail.unwrap_or(0),
    })
}

fn seconds_to_ns(s: f64, what: &str) -> Result<i64, ApiError> {
    if !s.is_finite() || s.abs() > 1e6 {
        return Err(ApiError::invalid(format!("{what} is {s}")));
    }
    Ok((s * 1e9).round() as i64)
}

impl WorldQuery {
    fn filter(&self) -> Result<v1::WorldFilter, ApiError> {
        filter(
            self.class.as_ref(),
            self.circle.as_ref(),
            self.polygon.as_ref(),
            self.level.as_ref(),
            self.min_existence,
            self.trail,
        )
    }

    /// The `GetSnapshot` request.
    ///
    /// # Errors
    /// A filter that does not parse, both `at_unix_ns` and `horizon_s`, or
    /// `rate_hz` (a stream's).
    pub fn to_request(&self) -> Result<v1::SnapshotRequest, ApiError> {
        if self.rate_hz.is_some() {
            return Err(ApiError::invalid(
                "rate_hz is for /api/v1/world/stream, not a single snapshot",
            ));
        }
        let when = match (self.at_unix_ns, self.horizon_s) {
            (Some(_), Some(_)) => {
                return Err(ApiError::invalid("give at_unix_ns or horizon_s, not both"));
            }
            (Some(t), None) => Some(v1::snapshot_request::When::PredictToUnixNs(t)),
            (None, Some(h)) => Some(v1::snapshot_request::When::HorizonNs(seconds_to_ns(
                h,
                "horizon_s",
            )?)),
            (None, None) => None,
        };
        Ok(v1::SnapshotRequest {
            filter: Some(self.filter()?),
            when,
        })
    }

    /// The `Subscribe` request.
    ///
    /// # Errors
    /// A filter that does not parse, or `at_unix_ns` (a stream is predicted
    /// relative to each sending).
    pub fn to_subscribe(&self) -> Result<v1::SubscribeRequest, ApiError> {
        if self.at_unix_ns.is_some() {
            return Err(ApiError::invalid(
                "at_unix_ns is for a single snapshot; a stream takes horizon_s",
            ));
        }
        Ok(v1::SubscribeRequest {
            filter: Some(self.filter()?),
            max_rate_hz: self.rate_hz.unwrap_or(0.0),
            horizon_ns: seconds_to_ns(self.horizon_s.unwrap_or(0.0), "horizon_s")?,
        })
    }
}

impl OccupancyQuery {
    /// The `QueryOccupancy` request.
    ///
    /// # Errors
    /// An instant or bucket that does not parse, or an unknown class.
    pub fn to_request(
        &self,
        zone_id: String,
        now_ns: i64,
    ) -> Result<v1::QueryOccupancyRequest, ApiError> {
        let to = match &self.to {
            Some(t) => parse_instant_ns(t, now_ns, "to")?,
            None => now_ns,
        };
        let from = match &self.from {
            Some(f) => parse_instant_ns(f, now_ns, "from")?,
            None => to.saturating_sub(DEFAULT_OCCUPANCY_SPAN_NS),
        };
        let bucket = match &self.bucket {
            Some(b) => parse_duration_ns(b, "bucket")?,
            None => DEFAULT_BUCKET_NS,
        };
        Ok(v1::QueryOccupancyRequest {
            zone_id,
            from_unix_ns: from,
            to_unix_ns: to,
            bucket_ns: bucket,
            classes: classes(self.class.as_ref())?,
        })
    }
}

impl HistoryQuery {
    /// The `GetTrackHistory` request.
    ///
    /// # Errors
    /// An instant that does not parse.
    pub fn to_request(
        &self,
        track_id: u64,
        now_ns: i64,
    ) -> Result<v1::TrackHistoryRequest, ApiError> {
        Ok(v1::TrackHistoryRequest {
            track_id,
            from_unix_ns: self
                .from
                .as_ref()
                .map(|f| parse_instant_ns(f, now_ns, "from"))
                .transpose()?
                .unwrap_or(0),
            to_unix_ns: self
                .to
                .as_ref()
                .map(|t| parse_instant_ns(t, now_ns, "to"))
                .transpose()?
                .unwrap_or(0),
            max_samples: self.max_samples.unwrap_or(0),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(e: ApiError) -> String {
        e.0.message().to_owned()
    }

    #[test]
    fn durations_and_instants() {
        assert_eq!(parse_duration_ns("60s", "b").unwrap(), 60_000_000_000);
        assert_eq!(parse_duration_ns("15m", "b").unwrap(), 900_000_000_000);
        assert_eq!(parse_duration_ns("500ms", "b").unwrap(), 500_000_000);
        assert_eq!(parse_duration_ns("2", "b").unwrap(), 2_000_000_000);
        assert!(msg(parse_duration_ns("3w", "bucket").unwrap_err()).contains("unit `w`"));
        assert!(msg(parse_duration_ns("-3s", "bucket").unwrap_err()).contains("bucket"));
        let now = 1_765_700_000_000_000_000;
        assert_eq!(parse_instant_ns("now", now, "to").unwrap(), now);
        assert_eq!(
            parse_instant_ns("-1h", now, "from").unwrap(),
            now - 3_600_000_000_000
        );
        assert_eq!(
            parse_instant_ns("1765700000.5", now, "from").unwrap(),
            1_765_700_000_500_000_000
        );
        assert!(msg(parse_instant_ns("nan", now, "from").unwrap_err()).contains("from"));
        assert!(msg(parse_instant_ns("1e30", now, "from").unwrap_err()).contains("Unix time"));
        assert!(msg(parse_instant_ns("yesterday", now, "from").unwrap_err()).contains("number"));
    }

    #[test]
    fn world_filters_become_the_grpc_filter() {
        let q = WorldQuery {
            class: Some("person,bed".into()),
            circle: Some("1.5,-2,3".into()),
            trail: Some(5),
            horizon_s: Some(0.2),
            ..WorldQuery::default()
        };
        let r = q.to_request().unwrap();
        let f = r.filter.unwrap();
        assert_eq!(
            f.classes,
            vec![v1::ObjectClass::Person as i32, v1::ObjectClass::Bed as i32]
        );
        let Some(v1::region::Shape::Circle(c)) = f.region.unwrap().shape else {
            panic!("not a circle");
        };
        assert!((c.radius_m - 3.0).abs() < 1e-12 && (c.center.unwrap().y_m + 2.0).abs() < 1e-12);
        assert_eq!(f.trail_points, 5);
        assert_eq!(
            r.when,
            Some(v1::snapshot_request::When::HorizonNs(200_000_000))
        );

        let bad = |q: WorldQuery| msg(q.to_request().unwrap_err());
        assert!(
            bad(WorldQuery {
                class: Some("cat".into()),
                ..Default::default()
            })
            .contains("`cat`")
        );
        assert!(
            bad(WorldQuery {
                circle: Some("1,2".into()),
                ..Default::default()
            })
            .contains("x_m,y_m,radius_m")
        );
        assert!(
            bad(WorldQuery {
                polygon: Some("0,0;1,x;1,1".into()),
                ..Default::default()
            })
            .contains("polygon")
        );
        assert!(
            bad(WorldQuery {
                at_unix_ns: Some(1),
                horizon_s: Some(1.0),
                ..Default::default()
            })
            .contains("not both")
        );
        let p = WorldQuery {
            polygon: Some("0,0;4,0;4,4".into()),
            ..Default::default()
        };
        let Some(v1::region::Shape::Polygon(poly)) = p
            .to_request()
            .unwrap()
            .filter
            .unwrap()
            .region
            .unwrap()
            .shape
        else {
            panic!("not a polygon");
        };
        assert_eq!(poly.vertices.len(), 3);
        assert!(
            bad(WorldQuery {
                rate_hz: Some(2.0),
                ..Default::default()
            })
            .contains("stream")
        );
        let stream = WorldQuery {
            rate_hz: Some(2.0),
            horizon_s: Some(0.1),
            ..Default::default()
        };
        let sub = stream.to_subscribe().unwrap();
        assert!((sub.max_rate_hz - 2.0).abs() < 1e-12 && sub.horizon_ns == 100_000_000);
        let at = WorldQuery {
            at_unix_ns: Some(5),
            ..Default::default()
        };
        assert!(msg(at.to_subscribe().unwrap_err()).contains("horizon_s"));
    }

    #[test]
    fn occupancy_defaults_to_the_last_hour_in_minutes() {
        let now = 2_000_000_000_000_000_000;
        let r = OccupancyQuery::default()
            .to_request("hall".into(), now)
            .unwrap();
        assert_eq!(r.to_unix_ns, now);
        assert_eq!(r.from_unix_ns, now - DEFAULT_OCCUPANCY_SPAN_NS);
        assert_eq!(r.bucket_ns, DEFAULT_BUCKET_NS);
    }
}
