//! Region of interest: which LiDAR returns can belong to objects.
//!
//! A node is static, so a binary bird's-eye grid in the `map` frame marks the
//! cells where objects can be; returns elsewhere (walls, pillars, furniture)
//! are dropped, and a height band drops the floor and the ceiling. The grid
//! is either loaded as a ROS `map_server` map (PGM or PNG image + YAML) or
//! learned from frames of the empty scene. Filtering costs O(points).

use crate::geometry::{Vec2, Vec3};

/// Returns between these heights above the floor are kept.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HeightBand {
    pub min_z_m: f64,
    pub max_z_m: f64,
}

impl Default for HeightBand {
    /// Above the floor's noise, below door frames and the ceiling.
    fn default() -> Self {
        Self {
            min_z_m: 0.1,
            max_z_m: 2.2,
        }
    }
}

/// A binary grid on the floor: `true` cells may hold objects.
#[derive(Debug, Clone, PartialEq)]
pub struct RoiGrid {
    /// `map` position of the lower-left corner of cell (0, 0).
    pub origin: Vec2,
    pub resolution_m: f64,
    pub width: usize,
    pub height: usize,
    /// Row-major from the bottom row (y grows with the row index).
    pub keep: Vec<bool>,
}

/// Why a map cannot be loaded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RoiError {
    #[error("PGM: {0}")]
    Pgm(String),
    #[error("PNG: {0}")]
    Png(String),
    #[error("map YAML: {0}")]
    Yaml(String),
    #[error("grid: {0}")]
    Grid(String),
}

impl RoiGrid {
    /// Cell of a floor point, if inside the grid.
    #[must_use]
    pub fn cell(&self, p: Vec2) -> Option<(usize, usize)> {
        let cx = ((p.x - self.origin.x) / self.resolution_m).floor();
        let cy = ((p.y - self.origin.y) / self.resolution_m).floor();
        if cx >= 0.0 && cy >= 0.0 && (cx as usize) < self.width && (cy as usize) < self.height {
            Some((cx as usize, cy as usize))
        } else {
            None
        }
    }

    /// Whether objects can be at `p` (outside the grid: no).
    #[must_use]
    pub fn contains(&self, p: Vec2) -> bool {
        self.cell(p)
            .is_some_and(|(x, y)| self.keep[y * self.width + x])
    }

    /// Learns the static background from frames of the empty scene: a cell
    /// hit (within the height band) in at least `static_fraction` of the
    /// frames is background, and so are its neighbours within `dilate_cells`
    /// (returns on walls scatter with range noise). Everything else inside
    /// `min..max` may hold objects.
    ///
    /// [`Self::learn`] with corridor's defaults: 0.1 m cells, background
    /// where hit in ≥ 20 % of the frames, dilated by one cell.
    ///
    /// # Errors
    /// As [`Self::learn`].
    pub fn learn_background<'a>(
        frames: impl IntoIterator<Item = &'a [Vec3]>,
        min: Vec2,
        max: Vec2,
        band: HeightBand,
    ) -> Result<Self, RoiError> {
        Self::learn(frames, min, max, 0.1, band, 0.2, 1)
    }

    /// # Errors
    /// For a bad resolution or bounds, or no frames.
    pub fn learn<'a>(
        frames: impl IntoIterator<Item = &'a [Vec3]>,
        min: Vec2,
        max: Vec2,
        resolution_m: f64,
        band: HeightBand,
        static_fraction: f64,
        dilate_cells: usize,
    ) -> Result<Self, RoiError> {
        if !(resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(RoiError::Grid(format!(
                "resolution {resolution_m} m must be > 0"
            )));
        }
        let width = ((max.x - min.x) / resolution_m).ceil();
        let height = ((max.y - min.y) / resolution_m).ceil();
        if !(width.is_finite()
            && height.is_finite()
            && width >= 1.0
            && height >= 1.0
            && width * height <= 1e8)
        {
            return Err(RoiError::Grid(
                "bounds must span at least one cell, at most 1e8 cells".into(),
            ));
        }
        let (width, height) = (width as usize, height as usize);
        let mut grid = Self {
            origin: min,
            resolution_m,
            width,
            height,
            keep: vec![true; width * height],
        };
        let mut hits = vec![0_u32; width * height];
        let mut frames_seen = 0_u32;
        let mut seen_this = vec![false; width * height];
        for points in frames {
            frames_seen += 1;
            seen_this.fill(false);
            for p in points {
                if p.z < band.min_z_m || p.z > band.max_z_m {
                    continue;
                }
                if let Some((x, y)) = grid.cell(p.xy()) {
                    seen_this[y * width + x] = true;
                }
            }
            for (h, &s) in hits.iter_mut().zip(&seen_this) {
                *h += u32::from(s);
            }
        }
        if frames_seen == 0 {
            return Err(RoiError::Grid("no frames to learn from".into()));
        }
        let need = (static_fraction * f64::from(frames_seen)).ceil().max(1.0) as u32;
        let d = dilate_cells as isize;
        for y in 0..height {
            for x in 0..width {
                if hits[y * width + x] < need {
                    continue;
                }
                for dy in -d..=d {
                    for dx in -d..=d {
                        let (nx, ny) = (x as isize + dx, y as isize + dy);
                        if nx >= 0 && ny >= 0 && (nx as usize) < width && (ny as usize) < height {
                            grid.keep[ny as usize * width + nx as usize] = false;
                        }
                    }
                }
            }
        }
        Ok(grid)
    }

    /// From a ROS `map_server` map: the image (PGM P2/P5, or PNG of any
    /// colour type and depth, told apart by their first bytes) and its YAML.
    /// Free cells (occupancy below `free_thresh`) may hold objects; occupied
    /// and unknown cells are background. As in `map_server`, a colour pixel's
    /// value is the mean of its colour channels, and a fully transparent
    /// pixel is unknown. Image row 0 is the top (largest y).
    ///
    /// # Errors
    /// On a malformed image or YAML.
    pub fn from_map_server(image: &[u8], yaml: &str) -> Result<Self, RoiError> {
        let meta = MapYaml::parse(yaml)?;
        let img = if image.starts_with(PNG_SIGNATURE) {
            Gray::from_png(image)?
        } else {
            Pgm::parse(image)?
        };
        let mut keep = vec![false; img.width * img.height];
        for row in 0..img.height {
            for col in 0..img.width {
                let i = row * img.width + col;
                let v = f64::from(img.pixels[i]) / f64::from(img.max_value);
                let occupancy = if meta.negate { v } else { 1.0 - v };
                let y = img.height - 1 - row;
                keep[y * img.width + col] = !img.transparent[i] && occupancy < meta.free_thresh;
            }
        }
        Ok(Self {
            origin: Vec2::new(meta.origin[0], meta.origin[1]),
            resolution_m: meta.resolution_m,
            width: img.width,
            height: img.height,
            keep,
        })
    }

    /// The grid as a `map_server` PGM (P5; 254 = keep/free, 0 = background).
    #[must_use]
    pub fn to_pgm(&self) -> Vec<u8> {
        let mut out = format!("P5\n{} {}\n255\n", self.width, self.height).into_bytes();
        for row in 0..self.height {
            let y = self.height - 1 - row;
            for x in 0..self.width {
                out.push(if self.keep[y * self.width + x] {
                    254
                } else {
                    0
                });
            }
        }
        out
    }

    /// The grid as an 8-bit grayscale PNG, same values as [`Self::to_pgm`].
    #[must_use]
    pub fn to_png(&self) -> Vec<u8> {
        let mut pixels = Vec::with_capacity(self.width * self.height);
        for row in 0..self.height {
            let y = self.height - 1 - row;
            pixels.extend(
                self.keep[y * self.width..(y + 1) * self.width]
                    .iter()
                    .map(|&k| if k { 254 } else { 0 }),
            );
        }
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        // Writing into a Vec cannot fail and the sizes agree by construction.
        let written = enc
            .write_header()
            .and_then(|mut w| w.write_image_data(&pixels));
        debug_assert!(written.is_ok(), "{written:?}");
        out
    }

    /// The YAML that goes with [`Self::to_pgm`] or [`Self::to_png`].
    #[must_use]
    pub fn to_yaml(&self, image: &str) -> String {
        format!(
            "image: {image}\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
            self.resolution_m, self.origin.x, self.origin.y
        )
    }
}

/// Region of interest: grid plus height band.
#[derive(Debug, Clone, PartialEq)]
pub struct Roi {
    pub grid: RoiGrid,
    pub band: HeightBand,
}

impl Roi {
    /// Whether a return at `p` (in `map`) may belong to an object.
    #[must_use]
    pub fn keep(&self, p: Vec3) -> bool {
        p.z >= self.band.min_z_m && p.z <= self.band.max_z_m && self.grid.contains(p.xy())
    }
}

/// The `image:` entry of a `map_server` YAML (the image's path, relative to
/// the YAML's folder unless absolute).
#[must_use]
pub fn map_server_image(yaml: &str) -> Option<String> {
    yaml.lines().find_map(|line| {
        let (k, v) = line.split('#').next()?.split_once(':')?;
        let v = v.trim().trim_matches(['"', '\'']);
        (k.trim() == "image" && !v.is_empty()).then(|| v.to_owned())
    })
}

const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";

/// A decoded single-channel map image.
struct Gray {
    width: usize,
    height: usize,
    max_value: u16,
    pixels: Vec<u16>,
    /// Fully transparent pixels (PNG alpha 0): unknown space.
    transparent: Vec<bool>,
}

impl Gray {
    fn from_png(bytes: &[u8]) -> Result<Self, RoiError> {
        let err = |e: png::DecodingError| RoiError::Png(e.to_string());
        let mut decoder = png::Decoder::new_with_limits(
            std::io::Cursor::new(bytes),
            png::Limits {
                bytes: MAX_MAP_PIXELS * 4,
            },
        );
        decoder.set_transformations(png::Transformations::normalize_to_color8());
        let mut reader = decoder.read_info().map_err(err)?;
        let size = reader
            .output_buffer_size()
            .ok_or_else(|| RoiError::Png("image too large".into()))?;
        let mut buf = vec![0; size];
        let info = reader.next_frame(&mut buf).map_err(err)?;
        let (width, height) = (info.width as usize, info.height as usize);
        if width == 0 || height == 0 || width * height > MAX_MAP_PIXELS {
            return Err(RoiError::Png("size must be 1..1e8 pixels".into()));
        }
        let (colour, alpha) = match info.color_type {
            png::ColorType::Grayscale => (1, false),
            png::ColorType::GrayscaleAlpha => (1, true),
            png::ColorType::Rgb => (3, false),
            png::ColorType::Rgba => (3, true),
            png::ColorType::Indexed => {
                return Err(RoiError::Png("palette left unexpanded".into()));
            }
        };
        let channels = colour + usize::from(alpha);
        let mut pixels = Vec::with_capacity(width * height);
        let mut transparent = Vec::with_capacity(width * height);
        for row in buf.chunks_exact(info.line_size).take(height) {
            for px in row[..width * channels].chunks_exact(channels) {
                let sum: u16 = px[..colour].iter().map(|&c| u16::from(c)).sum();
                pixels.push(sum / colour as u16);
                transparent.push(alpha && px[colour] == 0);
            }
        }
        Ok(Self {
            width,
            height,
            max_value: 255,
            pixels,
            transparent,
        })
    }
}

/// The largest map image accepted (pixels).
const MAX_MAP_PIXELS: usize = 100_000_000;

struct Pgm;

impl Pgm {
    fn parse(bytes: &[u8]) -> Result<Gray, RoiError> {
        let err = |m: &str| RoiError::Pgm(m.to_owned());
        let mut pos = 0;
        let mut token = || -> Result<String, RoiError> {
            loop {
                while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
                    pos += 1;
                }
                if pos < bytes.len() && bytes[pos] == b'#' {
                    while pos < bytes.len() && bytes[pos] != b'\n' {
                        pos += 1;
                    }
                    continue;
                }
                break;
            }
            let start = pos;
            while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
                pos += 1;
            }
            if start == pos {
                return Err(err("truncated header"));
            }
            Ok(String::from_utf8_lossy(&bytes[start..pos]).into_owned())
        };
        let magic = token()?;
        let num = |t: String| {
            t.parse::<usize>()
                .map_err(|_| RoiError::Pgm(format!("`{t}` is not a number")))
        };
        let width = num(token()?)?;
        let height = num(token()?)?;
        let max_value = num(token()?)?;
        if width == 0 || height == 0 || width.saturating_mul(height) > MAX_MAP_PIXELS {
            return Err(err("size must be 1..1e8 pixels"));
        }
        if !(1..=65535).contains(&max_value) {
            return Err(err("max value must be 1..65535"));
        }
        let n = width * height;
        let pixels = match magic.as_str() {
            "P5" => {
                let data = &bytes[(pos + 1).min(bytes.len())..];
                let wide = max_value > 255;
                let need = if wide { 2 * n } else { n };
                if data.len() < need {
                    return Err(err("truncated pixel data"));
                }
                if wide {
                    data.chunks_exact(2)
                        .take(n)
                        .map(|c| u16::from_be_bytes([c[0], c[1]]))
                        .collect()
                } else {
                    data[..n].iter().map(|&b| u16::from(b)).collect()
                }
            }
            "P2" => {
                let mut v = Vec::with_capacity(n);
                for _ in 0..n {
                    let t = token()?;
                    v.push(
                        t.parse::<u16>()
                            .map_err(|_| RoiError::Pgm(format!("pixel `{t}` is not a number")))?,
                    );
                }
                v
            }
            other => return Err(RoiError::Pgm(format!("`{other}` is not a PGM (P2 or P5)"))),
        };
        Ok(Gray {
            width,
            height,
            max_value: max_value as u16,
            pixels,
            transparent: vec![false; n],
        })
    }
}

struct MapYaml {
    resolution_m: f64,
    origin: [f64; 3],
    negate: bool,
    free_thresh: f64,
}

impl MapYaml {
    /// The flat `key: value` subset of YAML that map_server files use.
    fn parse(text: &str) -> Result<Self, RoiError> {
        let mut resolution = None;
        let mut origin = None;
        let mut negate = false;
        let mut free_thresh = 0.196;
        for line in text.lines() {
            let line = line.split('#').next().unwrap_or("").trim();
            let Some((k, v)) = line.split_once(':') else {
                continue;
            };
            let v = v.trim();
            let num = |s: &str| {
                s.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        RoiError::Yaml(format!("{} `{s}` is not a finite number", k.trim()))
                    })
            };
            match k.trim() {
                "resolution" => resolution = Some(num(v)?),
                "negate" => negate = matches!(v, "1" | "true"),
                "free_thresh" => free_thresh = num(v)?,
                "origin" => {
                    let inner = v.trim_start_matches('[').trim_end_matches(']');
                    let xs: Vec<f64> = inner.split(',').map(num).collect::<Result<_, _>>()?;
                    if xs.len() != 3 {
                        return Err(RoiError::Yaml("origin must be [x, y, yaw]".into()));
                    }
                    origin = Some([xs[0], xs[1], xs[2]]);
                }
                _ => {}
            }
        }
        let resolution_m = resolution.ok_or_else(|| RoiError::Yaml("missing resolution".into()))?;
        if resolution_m <= 0.0 {
            return Err(RoiError::Yaml("resolution must be > 0".into()));
        }
        let origin = origin.ok_or_else(|| RoiError::Yaml("missing origin".into()))?;
        if origin[2].abs() > 1e-9 {
            return Err(RoiError::Yaml(
                "rotated origins (yaw != 0) are not supported".into(),
            ));
        }
        Ok(Self {
            resolution_m,
            origin,
            negate,
            free_thresh,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learned_background_drops_walls_and_keeps_the_floor_area() {
        // A wall along y = 5 seen in every frame, a flicker seen once.
        let wall: Vec<Vec3> = (0..100)
            .map(|i| Vec3::new(f64::from(i) * 0.1, 5.02, 1.0))
            .collect();
        let mut once = wall.clone();
        once.push(Vec3::new(3.0, 2.0, 1.0));
        let floor_only = [Vec3::new(2.0, 2.0, 0.02)];
        let frames: Vec<&[Vec3]> = vec![&wall, &once, &wall, &floor_only];
        let g = RoiGrid::learn(
            frames,
            Vec2::new(0.0, 0.0),
            Vec2::new(10.0, 6.0),
            0.1,
            HeightBand::default(),
            0.5,
            1,
        )
        .unwrap();
        assert!(!g.contains(Vec2::new(4.0, 5.0)), "wall");
        assert!(!g.contains(Vec2::new(4.0, 4.92)), "dilated wall");
        assert!(
            g.contains(Vec2::new(3.0, 2.0)),
            "a transient is not background"
        );
        assert!(g.contains(Vec2::new(2.0, 2.0)));
        assert!(!g.contains(Vec2::new(-1.0, 2.0)), "outside the grid");
        let roi = Roi {
            grid: g,
            band: HeightBand::default(),
        };
        assert!(!roi.keep(Vec3::new(2.0, 2.0, 0.02)), "floor");
        assert!(roi.keep(Vec3::new(2.0, 2.0, 1.0)));
    }

    #[test]
    fn map_server_round_trip_and_clear_errors() {
        let frames: Vec<&[Vec3]> = vec![&[]];
        let mut g = RoiGrid::learn(
            frames,
            Vec2::new(-1.0, 2.0),
            Vec2::new(1.0, 3.0),
            0.5,
            HeightBand::default(),
            0.5,
            0,
        )
        .unwrap();
        g.keep[1] = false; // cell (1, 0): x in [-0.5, 0), y in [2, 2.5)
        let back = RoiGrid::from_map_server(&g.to_pgm(), &g.to_yaml("roi.pgm")).unwrap();
        assert_eq!(back, g);
        assert!(!back.contains(Vec2::new(-0.25, 2.2)) && back.contains(Vec2::new(-0.25, 2.7)));
        // ASCII PGM with a comment.
        let p2 = b"P2\n# roi\n2 1\n255\n254 0\n";
        let a = RoiGrid::from_map_server(p2, "resolution: 1\norigin: [0, 0, 0]\n").unwrap();
        assert!(a.contains(Vec2::new(0.5, 0.5)) && !a.contains(Vec2::new(1.5, 0.5)));
        let e =
            |pgm: &[u8], yaml: &str| RoiGrid::from_map_server(pgm, yaml).unwrap_err().to_string();
        assert_eq!(
            e(b"P6\n1 1\n255\n", "resolution: 1\norigin: [0,0,0]"),
            "PGM: `P6` is not a PGM (P2 or P5)"
        );
        assert_eq!(
            e(b"P5\n4 4\n255\n12", "resolution: 1\norigin: [0,0,0]"),
            "PGM: truncated pixel data"
        );
        assert_eq!(e(p2, "origin: [0,0,0]"), "map YAML: missing resolution");
        assert!(
            e(b"\x89PNG\r\n\x1a\nxx", "resolution: 1\norigin: [0,0,0]").starts_with("PNG: "),
            "a truncated PNG is a PNG error"
        );
        assert_eq!(
            e(p2, "resolution: nan\norigin: [0,0,0]"),
            "map YAML: resolution `nan` is not a finite number"
        );
    }

    #[test]
    fn png_maps_grayscale_and_colour_with_transparency() {
        let frames: Vec<&[Vec3]> = vec![&[]];
        let mut g = RoiGrid::learn(
            frames,
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 1.5),
            0.5,
            HeightBand::default(),
            0.5,
            0,
        )
        .unwrap();
        g.keep[2] = false;
        g.keep[5] = false;
        let yaml = g.to_yaml("roi.png");
        assert_eq!(map_server_image(&yaml).as_deref(), Some("roi.png"));
        assert_eq!(RoiGrid::from_map_server(&g.to_png(), &yaml).unwrap(), g);

        // A 2x1 RGBA map as GIMP would save it: white free, red (mean 85:
        // occupied) and a transparent white pixel (unknown).
        let mut bytes = Vec::new();
        let mut enc = png::Encoder::new(&mut bytes, 3, 1);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().unwrap();
        w.write_image_data(&[255, 255, 255, 255, 255, 0, 0, 255, 255, 255, 255, 0])
            .unwrap();
        w.finish().unwrap();
        let m = RoiGrid::from_map_server(&bytes, "resolution: 1\norigin: [0, 0, 0]").unwrap();
        assert_eq!(m.keep, vec![true, false, false]);
    }
}
