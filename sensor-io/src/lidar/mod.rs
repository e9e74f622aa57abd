//! Live LiDAR data: UDP packets decoded into returns, returns assembled
//! into scans at the azimuth wrap, and pcap captures of such packets.
//!
//! A vendor is one file: a [`PacketDecoder`] (payload → returns, with the
//! vendor's firing timing and azimuth interpolation) and its encoder for
//! tests. Velodyne VLP-16 is [`velodyne`]; another sensor (RoboSense Helios,
//! Ouster) adds a file beside it and a case in [`decoder_for`].

pub mod pcap;
pub mod velodyne;

use corridor_perception::geometry::LidarGeometry;

/// One decoded return, in the sensor frame (x forward, y left, z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Return {
    pub x_m: f32,
    pub y_m: f32,
    pub z_m: f32,
    pub intensity: f32,
    /// Elevation order, 0 = lowest.
    pub ring: u16,
    /// Counter-clockwise from x, [0, 2π).
    pub azimuth_rad: f32,
    pub range_m: f32,
    /// Firing instant, ns since the Unix epoch.
    pub time_unix_ns: i64,
    pub kind: ReturnKind,
}

/// Which echo of its firing a return is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReturnKind {
    Strongest,
    Last,
    /// Dual-return mode, when the strongest echo is also the last.
    Both,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    #[error("{vendor} packet of {got} bytes, expected {want}")]
    Size {
        vendor: &'static str,
        got: usize,
        want: usize,
    },
    #[error("{vendor} packet: block {block} has flag {flag:#06x}, expected 0xeeff")]
    Flag {
        vendor: &'static str,
        block: usize,
        flag: u16,
    },
    #[error("{vendor} packet: product id {product:#04x} is not a {model}")]
    Product {
        vendor: &'static str,
        product: u8,
        model: &'static str,
    },
    #[error("{vendor} packet: unknown return mode {mode:#04x}")]
    ReturnMode { vendor: &'static str, mode: u8 },
}

/// A sensor's packet format.
pub trait PacketDecoder: Send + std::fmt::Debug {
    /// The scan geometry the returns are numbered by.
    fn geometry(&self) -> LidarGeometry;
    /// Whether the head spins clockwise seen from above (Velodyne, Ouster,
    /// RoboSense all do): the counter-clockwise azimuth then falls with time.
    fn clockwise(&self) -> bool {
        true
    }
    /// Decodes one UDP payload received at `receive_unix_ns` (the host
    /// clock gives what the packet's own clock lacks, such as the hour);
    /// returns are appended to `out` in firing order.
    ///
    /// # Errors
    /// A payload that is not this sensor's data packet.
    fn decode(
        &mut self,
        payload: &[u8],
        receive_unix_ns: i64,
        out: &mut Vec<Return>,
    ) -> Result<(), PacketError>;
}

/// The decoder of a LiDAR model, by the names of
/// [`LidarGeometry::preset`] that have a packet format here.
#[must_use]
pub fn decoder_for(model: &str) -> Option<Box<dyn PacketDecoder>> {
    match model {
        "vlp16" => Some(Box::new(velodyne::Vlp16)),
        _ => None,
    }
}

/// A full revolution of returns.
#[derive(Debug, Clone, PartialEq)]
pub struct AssembledScan {
    /// Firing instant of its first return.
    pub stamp_unix_ns: i64,
    pub returns: Vec<Return>,
}

/// Cuts the stream of returns into revolutions where the head passes
/// `cut_rad` (0 by default: the sensor's +x axis).
#[derive(Debug)]
pub struct ScanAssembler {
    decoder: Box<dyn PacketDecoder>,
    cut_rad: f32,
    current: Vec<Return>,
    /// Azimuth of the previous return, relative to the cut.
    previous: Option<f32>,
    scratch: Vec<Return>,
}

impl ScanAssembler {
    #[must_use]
    pub fn new(decoder: Box<dyn PacketDecoder>) -> Self {
        Self {
            decoder,
            cut_rad: 0.0,
            current: Vec::new(),
            previous: None,
            scratch: Vec::new(),
        }
    }

    #[must_use]
    pub fn geometry(&self) -> LidarGeometry {
        self.decoder.geometry()
    }

    /// Feeds one packet; returns the scans it completed (at most one for a
    /// sensor spinning at its rate).
    ///
    /// # Errors
    /// A packet the decoder refuses (the scan so far is kept).
    pub fn push(
        &mut self,
        payload: &[u8],
        receive_unix_ns: i64,
    ) -> Result<Vec<AssembledScan>, PacketError> {
        self.scratch.clear();
        self.decoder
            .decode(payload, receive_unix_ns, &mut self.scratch)?;
        let mut done = Vec::new();
        let tau = std::f32::consts::TAU;
        for r in self.scratch.drain(..) {
            // Angle swept since the cut, in the direction of spin.
            let swept = if self.decoder.clockwise() {
                self.cut_rad - r.azimuth_rad
            } else {
                r.azimuth_rad - self.cut_rad
            };
            let rel = swept.rem_euclid(tau);
            // It grows with firing; a drop of more than half a turn is the wrap.
            if let Some(prev) = self.previous
                && rel + std::f32::consts::PI < prev
                && !self.current.is_empty()
            {
                done.push(AssembledScan {
                    stamp_unix_ns: self.current[0].time_unix_ns,
                    returns: std::mem::take(&mut self.current),
                });
            }
            self.previous = Some(rel);
            self.current.push(r);
        }
        Ok(done)
    }

    /// The partial scan left at the end of a stream.
    pub fn finish(&mut self) -> Option<AssembledScan> {
        self.previous = None;
        (!self.current.is_empty()).then(|| AssembledScan {
            stamp_unix_ns: self.current[0].time_unix_ns,
            returns: std::mem::take(&mut self.current),
        })
    }
}
