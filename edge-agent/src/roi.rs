//! A node's region of interest: a map_server map from disk, or learned
//! from a real sensor's first scans.

use std::path::{Path, PathBuf};

use corridor_perception::geometry::{Vec2, Vec3};
use corridor_perception::roi::{HeightBand, Roi, RoiError, RoiGrid, map_server_image};

/// Why a map file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum MapLoadError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: no `image:` entry")]
    NoImage { path: PathBuf },
    #[error("{path}: {source}")]
    Map { path: PathBuf, source: RoiError },
}

/// Loads a ROS `map_server` map: the YAML at `yaml_path` and the PGM or PNG
/// image it names (relative to the YAML's folder unless absolute).
///
/// # Errors
/// When a file cannot be read or is malformed; the error names the file.
pub fn load_map(yaml_path: &Path) -> Result<RoiGrid, MapLoadError> {
    let read = |path: &Path| {
        std::fs::read(path).map_err(|source| MapLoadError::Io {
            path: path.to_path_buf(),
            source,
        })
    };
    let yaml = String::from_utf8_lossy(&read(yaml_path)?).into_owned();
    let image = map_server_image(&yaml).ok_or_else(|| MapLoadError::NoImage {
        path: yaml_path.to_path_buf(),
    })?;
    let image_path = yaml_path
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(image);
    let bytes = read(&image_path)?;
    RoiGrid::from_map_server(&bytes, &yaml).map_err(|source| MapLoadError::Map {
        path: image_path,
        source,
    })
}

/// The ROI of a map file: its grid with the default height band.
///
/// # Errors
/// As [`load_map`].
pub fn load_roi(yaml_path: &Path) -> Result<Roi, MapLoadError> {
    Ok(Roi {
        grid: load_map(yaml_path)?,
        band: HeightBand::default(),
    })
}

/// The ROI learned from a sensor's first scans (map frame): cells hit in
/// most of them are background. Use a map file where people may stand still
/// while those scans were taken.
///
/// # Errors
/// When the scans hold no points.
pub fn learned_from_scans(first_scans_map: &[Vec<Vec3>]) -> Result<Roi, String> {
    let (mut lo, mut hi) = (
        Vec2::new(f64::INFINITY, f64::INFINITY),
        Vec2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    for p in first_scans_map.iter().flatten() {
        lo = Vec2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Vec2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    if !(lo.x.is_finite() && hi.x.is_finite()) {
        return Err("the first scans hold no points".into());
    }
    let band = HeightBand::default();
    let grid = RoiGrid::learn_background(
        first_scans_map.iter().map(Vec::as_slice),
        Vec2::new(lo.x - 0.5, lo.y - 0.5),
        Vec2::new(hi.x + 0.5, hi.y + 0.5),
        band,
    )
    .map_err(|e| e.to_string())?;
    Ok(Roi { grid, band })
}

/// The ROI of a recorded or live sensor: the map file when one is
/// configured (`perception.roi_map`), else learned from its first scans.
///
/// # Errors
/// An unreadable map, or first scans without points.
pub fn map_or_learned(
    roi_map: Option<&Path>,
    first_scans_map: &[Vec<Vec3>],
) -> Result<Roi, String> {
    match roi_map {
        Some(yaml) => load_roi(yaml).map_err(|e| e.to_string()),
        None => learned_from_scans(first_scans_map),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use corridor_perception::geometry::Vec2;

    fn grid() -> RoiGrid {
        RoiGrid {
            origin: Vec2::new(-2.0, 1.0),
            resolution_m: 0.25,
            width: 4,
            height: 3,
            keep: (0..12).map(|i| i % 5 != 0).collect(),
        }
    }

    #[test]
    fn loads_png_and_pgm_maps_relative_to_the_yaml() {
        let dir = tempfile::tempdir().unwrap();
        let g = grid();
        std::fs::create_dir(dir.path().join("maps")).unwrap();
        std::fs::write(dir.path().join("maps/roi.png"), g.to_png()).unwrap();
        std::fs::write(dir.path().join("maps/roi.pgm"), g.to_pgm()).unwrap();
        std::fs::write(dir.path().join("maps/png.yaml"), g.to_yaml("roi.png")).unwrap();
        std::fs::write(dir.path().join("maps/pgm.yaml"), g.to_yaml("roi.pgm")).unwrap();
        assert_eq!(load_map(&dir.path().join("maps/png.yaml")).unwrap(), g);
        assert_eq!(load_map(&dir.path().join("maps/pgm.yaml")).unwrap(), g);
    }

    #[test]
    fn errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let yaml = dir.path().join("m.yaml");
        std::fs::write(&yaml, "resolution: 0.1\norigin: [0, 0, 0]\n").unwrap();
        assert!(
            load_map(&yaml)
                .unwrap_err()
                .to_string()
                .ends_with("m.yaml: no `image:` entry")
        );
        std::fs::write(&yaml, grid().to_yaml("gone.png")).unwrap();
        assert!(
            load_map(&yaml)
                .unwrap_err()
                .to_string()
                .contains("gone.png")
        );
        std::fs::write(dir.path().join("bad.png"), b"\x89PNG\r\n\x1a\nbroken").unwrap();
        std::fs::write(&yaml, grid().to_yaml("bad.png")).unwrap();
        let e = load_map(&yaml).unwrap_err().to_string();
        assert!(e.contains("bad.png: PNG: "), "{e}");
    }
}
