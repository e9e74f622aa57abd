//! `corridor watch`: a robot's view of the world, printed live. A Rust
//! example client of the `WorldState` service: one `GetSnapshot` for now,
//! then a `Subscribe` stream filtered to a circle and classes.

use std::io::Write;
use std::time::Duration;

use anyhow::Context as _;
use corridor_proto::convert::class_from_proto;
use corridor_proto::v1;
use corridor_proto::v1::world_state_client::WorldStateClient;

/// What to watch.
#[derive(Debug, Clone)]
pub struct WatchOptions {
    /// `http://host:port` of the server's gRPC.
    pub server: String,
    /// Circle `(x_m, y_m, radius_m)` in the map frame; none = everything.
    pub region: Option<(f64, f64, f64)>,
    pub classes: Vec<v1::ObjectClass>,
    pub rate_hz: f64,
    /// Stop after this many snapshots (none = until the stream ends).
    pub count: Option<u64>,
    /// How long to wait for the server.
    pub connect_timeout: Duration,
    /// The client token (robot or operator), when the server needs one.
    pub token: Option<String>,
    /// For an `https://` server: the CA certificate (PEM) it must chain to.
    pub ca_pem: Option<std::path::PathBuf>,
}

/// Parses `x,y,r`.
///
/// # Errors
/// Not three finite numbers with r > 0.
pub fn parse_region(s: &str) -> anyhow::Result<(f64, f64, f64)> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--region `{s}`: expected x_m,y_m,radius_m"))?;
    match v[..] {
        [x, y, r] if x.is_finite() && y.is_finite() && r.is_finite() && r > 0.0 => Ok((x, y, r)),
        _ => anyhow::bail!("--region `{s}`: expected x_m,y_m,radius_m with radius > 0"),
    }
}

/// Parses `person,bed`.
///
/// # Errors
/// A name that is not a class.
pub fn parse_classes(s: &str) -> anyhow::Result<Vec<v1::ObjectClass>> {
    s.split(',')
        .filter(|c| !c.trim().is_empty())
        .map(|c| {
            let name = c.trim();
            v1::ObjectClass::from_str_name(&format!("OBJECT_CLASS_{}", name.to_ascii_uppercase()))
                .filter(|c| *c != v1::ObjectClass::Unspecified)
                .with_context(|| {
                    format!("--classes: `{name}` is not one of person, bed, robot, unknown")
                })
        })
        .collect()
}

/// One line per snapshot: time, cycle, objects (class#id position speed
/// \[distance\]).
#[must_use]
pub fn describe(s: &v1::WorldSnapshot, region: Option<(f64, f64, f64)>) -> String {
    let mut objects: Vec<&v1::TrackedObject> = s.objects.iter().collect();
    let centre = region.map(|(x, y, _)| (x, y));
    let dist = |o: &v1::TrackedObject| {
        let st = o.state.unwrap_or_default();
        centre.map_or(0.0, |(x, y)| (st.x_m - x).hypot(st.y_m - y))
    };
    objects.sort_by(|a, b| dist(a).total_cmp(&dist(b)).then(a.id.cmp(&b.id)));
    let secs = s.stamp_unix_ns.rem_euclid(86_400_000_000_000) as f64 * 1e-9;
    let (h, m, sec) = (
        (secs / 3600.0) as u32,
        ((secs % 3600.0) / 60.0) as u32,
        secs % 60.0,
    );
    let mut line = format!(
        "{h:02}:{m:02}:{sec:06.3} UTC cycle {:>6}: {} object{}",
        s.fusion_cycle,
        objects.len(),
        if objects.len() == 1 { "" } else { "s" }
    );
    for o in objects {
        let st = o.state.unwrap_or_default();
        let class = v1::ObjectClass::try_from(o.object_class)
            .map(|c| format!("{:?}", class_from_proto(c)).to_ascii_lowercase())
            .unwrap_or_else(|_| "?".into());
        line.push_str(&format!(
            " | {class}#{} ({:.2}, {:.2}) {:.2} m/s",
            o.id, st.x_m, st.y_m, st.speed_mps
        ));
        if centre.is_some() {
            line.push_str(&format!(" {:.1} m", dist(o)));
        }
    }
    line
}

/// Connects, prints the snapshot for now, then the subscription.
///
/// # Errors
/// No server, or the server refuses the request.
pub async fn run(options: WatchOptions, out: &mut (dyn Write + Send)) -> anyhow::Result<()> {
    let mut endpoint = tonic::transport::Endpoint::from_shared(options.server.clone())
        .with_context(|| format!("--server `{}` is not a URI", options.server))?
        .connect_timeout(options.connect_timeout);
    match (&options.ca_pem, options.server.starts_with("https://")) {
        (Some(ca), true) => {
            let pem = std::fs::read(ca).with_context(|| format!("--ca-pem {}", ca.display()))?;
            endpoint = endpoint.tls_config(
                tonic::transport::ClientTlsConfig::new()
                    .ca_certificate(tonic::transport::Certificate::from_pem(pem)),
            )?;
        }
        (None, true) => {
            anyhow::bail!("an https:// server needs --ca-pem (the CA of its certificate)")
        }
        (Some(_), false) => anyhow::bail!("--ca-pem is for an https:// server"),
        (None, false) => {}
    }
    let channel = endpoint
        .connect()
        .await
        .with_context(|| format!("connecting to {}", options.server))?;
    let bearer: Option<tonic::metadata::MetadataValue<_>> = options
        .token
        .as_deref()
        .map(|t| format!("Bearer {t}").parse())
        .transpose()
        .context("--token holds characters a header cannot carry")?;
    let mut client =
        WorldStateClient::with_interceptor(channel, move |mut req: tonic::Request<()>| {
            if let Some(b) = &bearer {
                req.metadata_mut().insert("authorization", b.clone());
            }
            Ok(req)
        });
    let filter = v1::WorldFilter {
        region: options.region.map(|(x, y, r)| v1::Region {
            shape: Some(v1::region::Shape::Circle(v1::Circle {
                center: Some(v1::Point2 { x_m: x, y_m: y }),
                radius_m: r,
            })),
        }),
        classes: options.classes.iter().map(|c| *c as i32).collect(),
        ..v1::WorldFilter::default()
    };
    let now = client
        .get_snapshot(v1::SnapshotRequest {
            filter: Some(filter.clone()),
            when: None,
        })
        .await
        .map_err(|s| anyhow::anyhow!("GetSnapshot: {}: {}", s.code(), s.message()))?
        .into_inner();
    writeln!(out, "now   {}", describe(&now, options.region))?;
    out.flush()?;
    let mut stream = client
        .subscribe(v1::SubscribeRequest {
            filter: Some(filter),
            max_rate_hz: options.rate_hz,
            horizon_ns: 0,
        })
        .await
        .map_err(|s| anyhow::anyhow!("Subscribe: {}: {}", s.code(), s.message()))?
        .into_inner();
    let mut seen = 0_u64;
    while let Some(snap) = stream
        .message()
        .await
        .map_err(|s| anyhow::anyhow!("Subscribe: {}: {}", s.code(), s.message()))?
    {
        let skipped = if snap.dropped_since_last > 0 {
            format!(" ({} skipped)", snap.dropped_since_last)
        } else {
            String::new()
        };
        writeln!(out, "live  {}{skipped}", describe(&snap, options.region))?;
        out.flush()?;
        seen += 1;
        if options.count.is_some_and(|c| seen >= c) {
            break;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_parse_or_say_why() {
        assert_eq!(parse_region("1,2.5,3").unwrap(), (1.0, 2.5, 3.0));
        assert!(
            parse_region("1,2")
                .unwrap_err()
                .to_string()
                .contains("x_m,y_m,radius_m")
        );
        assert!(parse_region("1,2,-3").is_err());
        assert!(parse_region("1,nan,3").is_err());
        assert_eq!(
            parse_classes("person,bed").unwrap(),
            vec![v1::ObjectClass::Person, v1::ObjectClass::Bed]
        );
        assert!(
            parse_classes("cat")
                .unwrap_err()
                .to_string()
                .contains("`cat`")
        );
        assert!(parse_classes("unspecified").is_err());
    }

    #[test]
    fn lines_sort_by_distance_from_the_centre() {
        let obj = |id, x: f64| v1::TrackedObject {
            id,
            object_class: v1::ObjectClass::Person as i32,
            state: Some(v1::ObjectState {
                x_m: x,
                ..Default::default()
            }),
            ..Default::default()
        };
        let s = v1::WorldSnapshot {
            stamp_unix_ns: 3_600_000_000_000 + 61_500_000_000,
            fusion_cycle: 7,
            objects: vec![obj(1, 5.0), obj(2, 1.0)],
            ..Default::default()
        };
        let line = describe(&s, Some((0.0, 0.0, 10.0)));
        assert!(
            line.starts_with("01:01:01.500 UTC cycle      7: 2 objects"),
            "{line}"
        );
        let near = line.find("person#2").unwrap();
        let far = line.find("person#1").unwrap();
        assert!(near < far, "{line}");
        assert!(line.contains("1.0 m"), "{line}");
    }
}
