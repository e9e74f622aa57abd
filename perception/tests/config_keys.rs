//! Every table of the perception settings a person writes (a server's
//! `[fusion]`, a node's `[perception.local]` and `[perception.tracker]`,
//! each nested table included) refuses a key it does not read, and reads
//! the defaults it serializes back to themselves: a misspelt key must be
//! named, never left silently at its default.

use corridor_perception::cluster::{ClusterMethod, DbscanParams};
use corridor_perception::fusion::FusionConfig;
use corridor_perception::pipeline::LocalConfig;
use corridor_perception::tracking::TrackerConfig;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;

/// The paths of every table (JSON object) in `v`, the top one first.
fn tables(v: &Value, path: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    if let Value::Object(map) = v {
        out.push(path.clone());
        for (k, child) in map {
            path.push(k.clone());
            tables(child, path, out);
            path.pop();
        }
    }
}

fn table_at<'a>(v: &'a mut Value, path: &[String]) -> &'a mut serde_json::Map<String, Value> {
    let mut t = v;
    for k in path {
        t = &mut t[k.as_str()];
    }
    t.as_object_mut().expect("a table")
}

/// Checks `value`'s every table: the defaults read back, and a key added
/// to any one of them is refused by name. Returns how many tables it
/// checked.
fn every_table_refuses_an_unknown_key<T>(value: &T) -> usize
where
    T: Serialize + DeserializeOwned + PartialEq + std::fmt::Debug,
{
    let json = serde_json::to_value(value).unwrap();
    let back: T = serde_json::from_value(json.clone()).unwrap();
    assert_eq!(&back, value, "the defaults read back as themselves");
    let mut paths = Vec::new();
    tables(&json, &mut Vec::new(), &mut paths);
    for path in &paths {
        let mut bad = json.clone();
        table_at(&mut bad, path).insert("misspelt_key".into(), Value::from(1));
        let Err(e) = serde_json::from_value::<T>(bad) else {
            panic!("a key added to table {path:?} was accepted");
        };
        assert!(e.to_string().contains("misspelt_key"), "{path:?}: {e}");
    }
    paths.len()
}

#[test]
fn every_perception_table_refuses_a_key_it_does_not_read() {
    // FusionConfig: the top table and the two class models
    assert_eq!(
        every_table_refuses_an_unknown_key(&FusionConfig::default()),
        3
    );
    assert_eq!(
        every_table_refuses_an_unknown_key(&TrackerConfig::default()),
        3
    );
    // LocalConfig: the top table, the cluster method, the filter, the bed model
    let local = LocalConfig::default();
    assert_eq!(every_table_refuses_an_unknown_key(&local), 4);
    let dbscan = LocalConfig {
        cluster: ClusterMethod::Dbscan(DbscanParams::DBSCAN1),
        ..local
    };
    assert_eq!(every_table_refuses_an_unknown_key(&dbscan), 4);
}
