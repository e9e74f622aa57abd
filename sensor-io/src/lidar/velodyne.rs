//! Velodyne VLP-16 ("Puck") data packets, as the VLP-16 user manual
//! (rev. E, §9) lays them out: a 1206-byte UDP payload of 12 blocks (flag
//! 0xFFEE, azimuth in 0.01°, 2 firing sequences × 16 channels of distance in
//! 2 mm and reflectivity), a 4-byte timestamp (µs past the hour) and the
//! return mode and product id.
//!
//! - Firing timing: a laser every 2.304 µs, a sequence every 55.296 µs; in
//!   dual-return mode two consecutive blocks carry the same firings (last,
//!   then strongest), so time and azimuth advance every other block.
//! - Azimuth of each firing is interpolated between its block's azimuth and
//!   the next firing block's, in proportion to its firing time (the last
//!   block of a packet uses the gap before it), then rounded to the packet's
//!   0.01° as the ROS driver does.
//! - Coordinates follow the ROS driver: x = R·cos ω·cos α, y = −R·cos ω·sin α,
//!   z = R·sin ω + the laser's vertical offset (manual table 9-1: the beams
//!   leave the head up to ±11.2 mm from its centre), α the sensor's
//!   clockwise azimuth; a channel of distance 0 is no return.
//! - The hour comes from the host's receive time: the packet's µs past the
//!   hour are placed in the hour nearest it.

use std::f64::consts::TAU;

use corridor_perception::geometry::LidarGeometry;

use super::{PacketDecoder, PacketError, Return, ReturnKind};

pub const PACKET_BYTES: usize = 1206;
const BLOCKS: usize = 12;
const BLOCK_BYTES: usize = 100;
const CHANNELS: usize = 32;
const LASERS: usize = 16;
const BLOCK_FLAG: u16 = 0xEEFF;
const FIRING_NS: i64 = 2_304;
const SEQUENCE_NS: i64 = 55_296;
const SEQUENCE_US: f64 = SEQUENCE_NS as f64 * 1e-3;
const DISTANCE_UNIT_M: f64 = 0.002;
pub const PRODUCT_VLP16: u8 = 0x22;

/// Return modes (factory byte 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReturnMode {
    Strongest = 0x37,
    Last = 0x38,
    Dual = 0x39,
}

/// Vertical angle of each laser id, degrees (manual table 9-1).
const ELEVATION_DEG: [f64; LASERS] = [
    -15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0,
];

/// Vertical offset of each laser id from the head's centre, mm (table 9-1).
const VERTICAL_OFFSET_MM: [f64; LASERS] = [
    11.2, -0.7, 9.7, -2.2, 8.1, -3.7, 6.6, -5.1, 5.1, -6.6, 3.7, -8.1, 2.2, -9.7, 0.7, -11.2,
];

/// Laser id → ring (elevation order): even ids are −15°…−1°, odd +1°…+15°.
#[must_use]
pub fn ring_of_laser(laser: usize) -> u16 {
    (if laser.is_multiple_of(2) {
        laser / 2
    } else {
        8 + laser / 2
    }) as u16
}

/// Ring → laser id (the inverse of [`ring_of_laser`]).
#[must_use]
pub fn laser_of_ring(ring: u16) -> usize {
    let r = usize::from(ring);
    if r < 8 { 2 * r } else { 2 * (r - 8) + 1 }
}

const HOUR_NS: i64 = 3_600_000_000_000;

/// The VLP-16 decoder.
#[derive(Debug, Default)]
pub struct Vlp16;

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

/// µs past the hour, placed in the hour nearest `receive_unix_ns`.
fn packet_time_ns(us_past_hour: u32, receive_unix_ns: i64) -> i64 {
    let within = i64::from(us_past_hour) * 1000;
    let hour = receive_unix_ns.div_euclid(HOUR_NS) * HOUR_NS;
    [
        hour.checked_sub(HOUR_NS),
        Some(hour),
        hour.checked_add(HOUR_NS),
    ]
    .into_iter()
    .flatten()
    .filter_map(|h| h.checked_add(within))
    .min_by_key(|t| t.abs_diff(receive_unix_ns))
    .unwrap_or(receive_unix_ns)
}

impl PacketDecoder for Vlp16 {
    fn geometry(&self) -> LidarGeometry {
        LidarGeometry::vlp16()
    }

    fn decode(
        &mut self,
        p: &[u8],
        receive_unix_ns: i64,
        out: &mut Vec<Return>,
    ) -> Result<(), PacketError> {
        const VENDOR: &str = "Velodyne";
        if p.len() != PACKET_BYTES {
            return Err(PacketError::Size {
                vendor: VENDOR,
                got: p.len(),
                want: PACKET_BYTES,
            });
        }
        let mode = match p[1204] {
            0x37 => ReturnMode::Strongest,
            0x38 => ReturnMode::Last,
            0x39 => ReturnMode::Dual,
            m => {
                return Err(PacketError::ReturnMode {
                    vendor: VENDOR,
                    mode: m,
                });
            }
        };
        if p[1205] != PRODUCT_VLP16 {
            return Err(PacketError::Product {
                vendor: VENDOR,
                product: p[1205],
                model: "VLP-16",
            });
        }
        for b in 0..BLOCKS {
            let flag = u16_at(p, b * BLOCK_BYTES);
            if flag != BLOCK_FLAG {
                return Err(PacketError::Flag {
                    vendor: VENDOR,
                    block: b,
                    flag,
                });
            }
        }
        let t0 = packet_time_ns(
            u32::from_le_bytes([p[1200], p[1201], p[1202], p[1203]]),
            receive_unix_ns,
        );
        // In the packet's unit, 0.01°.
        let azimuth = |b: usize| f64::from(u16_at(p, b * BLOCK_BYTES + 2));
        // Blocks per firing: 2 in dual mode (last, strongest).
        let step = if mode == ReturnMode::Dual { 2 } else { 1 };
        for b in 0..BLOCKS {
            let firing = b / step;
            let gap = if b + step < BLOCKS {
                (azimuth(b + step) - azimuth(b)).rem_euclid(36000.0)
            } else {
                (azimuth(b) - azimuth(b - step)).rem_euclid(36000.0)
            };
            let block_us = 2.0 * SEQUENCE_US;
            for ch in 0..CHANNELS {
                let at = b * BLOCK_BYTES + 4 + ch * 3;
                let distance = u16_at(p, at);
                if distance == 0 {
                    continue;
                }
                // Dual mode: block pairs (last, strongest); an echo that is
                // both comes once, as `Both`.
                let paired = |other: usize| u16_at(p, other * BLOCK_BYTES + 4 + ch * 3) == distance;
                let kind = match mode {
                    ReturnMode::Strongest => ReturnKind::Strongest,
                    ReturnMode::Last => ReturnKind::Last,
                    ReturnMode::Dual if b % 2 == 1 && paired(b - 1) => continue,
                    ReturnMode::Dual if b % 2 == 1 => ReturnKind::Strongest,
                    ReturnMode::Dual if paired(b + 1) => ReturnKind::Both,
                    ReturnMode::Dual => ReturnKind::Last,
                };
                let (seq, laser) = (ch / LASERS, ch % LASERS);
                // In whole ns, so that gap · offset / block is exact (2.5 stays 2.5).
                let offset_ns = seq as i64 * SEQUENCE_NS + laser as i64 * FIRING_NS;
                let offset_us = offset_ns as f64 * 1e-3;
                // Rounded to the packet's 0.01°, as the ROS driver and
                // velodyne-decoder do.
                let step_h = (gap as i64 * offset_ns) as f64 / (2 * SEQUENCE_NS) as f64;
                let alpha_deg = (azimuth(b) + step_h.round()).rem_euclid(36000.0) * 0.01;
                let alpha = alpha_deg.to_radians();
                let omega = ELEVATION_DEG[laser].to_radians();
                let r = f64::from(distance) * DISTANCE_UNIT_M;
                let xy = r * omega.cos();
                let time_us = firing as f64 * block_us + offset_us;
                out.push(Return {
                    x_m: (xy * alpha.cos()) as f32,
                    y_m: (-xy * alpha.sin()) as f32,
                    z_m: (r * omega.sin() + VERTICAL_OFFSET_MM[laser] * 1e-3) as f32,
                    intensity: f32::from(p[at + 2]),
                    ring: ring_of_laser(laser),
                    azimuth_rad: (-alpha).rem_euclid(TAU) as f32,
                    range_m: r as f32,
                    time_unix_ns: t0.saturating_add((time_us * 1000.0).round() as i64),
                    kind,
                });
            }
        }
        Ok(())
    }
}

/// One return to encode: ring (elevation order), column (firing sequence
/// index within the revolution, 0.2° apart at 10 Hz), range, intensity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Firing {
    pub ring: u16,
    pub column: usize,
    pub range_m: f64,
    pub intensity: u8,
    /// Dual mode only: a last return at this range besides the strongest.
    pub last_range_m: Option<f64>,
}

/// Encodes one revolution of `columns` firing sequences (1800 for a VLP-16
/// at 10 Hz) as data packets, the first firing at `start_us_past_hour`;
/// block azimuths are column · 360°/columns. Two sequences per block, 12
/// blocks per packet (6 in dual mode, each twice).
#[must_use]
pub fn encode_revolution(
    firings: &[Firing],
    columns: usize,
    start_us_past_hour: u32,
    mode: ReturnMode,
) -> Vec<[u8; PACKET_BYTES]> {
    // (column, laser) → (distance, reflectivity, last distance)
    let mut grid = vec![[(0_u16, 0_u8, 0_u16); LASERS]; columns];
    for f in firings {
        if f.column < columns && usize::from(f.ring) < LASERS {
            let d = |r: f64| (r / DISTANCE_UNIT_M).round().clamp(0.0, 65535.0) as u16;
            grid[f.column][laser_of_ring(f.ring)] =
                (d(f.range_m), f.intensity, f.last_range_m.map_or(0, d));
        }
    }
    let per_block = 2; // sequences
    let firing_blocks_per_packet = if mode == ReturnMode::Dual {
        BLOCKS / 2
    } else {
        BLOCKS
    };
    let block_us = 2.0 * SEQUENCE_US;
    let mut packets = Vec::new();
    let mut column = 0;
    let mut firing_block = 0_usize;
    while column < columns {
        let mut p = [0_u8; PACKET_BYTES];
        let t_us = f64::from(start_us_past_hour) + firing_block as f64 * block_us;
        for fb in 0..firing_blocks_per_packet {
            let c0 = column + fb * per_block;
            let az = ((c0 % columns) as f64 * 36000.0 / columns as f64).round() as u16;
            let copies: &[bool] = if mode == ReturnMode::Dual {
                &[true, false]
            } else {
                &[false]
            };
            for (k, &last) in copies.iter().enumerate() {
                let b = fb * copies.len() + k;
                let base = b * BLOCK_BYTES;
                p[base..base + 2].copy_from_slice(&BLOCK_FLAG.to_le_bytes());
                p[base + 2..base + 4].copy_from_slice(&az.to_le_bytes());
                for seq in 0..per_block {
                    let c = c0 + seq;
                    let empty = [(0, 0, 0); LASERS];
                    let lasers = grid.get(c).unwrap_or(&empty);
                    for (laser, &(d, refl, d_last)) in lasers.iter().enumerate() {
                        let d = if last && d_last != 0 { d_last } else { d };
                        let at = base + 4 + (seq * LASERS + laser) * 3;
                        p[at..at + 2].copy_from_slice(&d.to_le_bytes());
                        p[at + 2] = refl;
                    }
                }
            }
        }
        let ts = (t_us.round() as u64 % 3_600_000_000) as u32;
        p[1200..1204].copy_from_slice(&ts.to_le_bytes());
        p[1204] = mode as u8;
        p[1205] = PRODUCT_VLP16;
        packets.push(p);
        column += firing_blocks_per_packet * per_block;
        firing_block += firing_blocks_per_packet;
    }
    packets
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rings_and_lasers_are_inverse_and_in_elevation_order() {
        for l in 0..LASERS {
            assert_eq!(laser_of_ring(ring_of_laser(l)), l);
        }
        let g = LidarGeometry::vlp16();
        for (l, want) in ELEVATION_DEG.iter().enumerate() {
            let e = g.ring_elevations_rad[usize::from(ring_of_laser(l))].to_degrees();
            assert!((e - want).abs() < 1e-9, "laser {l}");
        }
    }

    #[test]
    fn a_revolution_round_trips_through_packets() {
        let firings: Vec<Firing> = (0..1800)
            .step_by(7)
            .map(|c| Firing {
                ring: (c % 16) as u16,
                column: c,
                range_m: 1.0 + (c as f64) * 0.01,
                intensity: (c % 256) as u8,
                last_range_m: None,
            })
            .collect();
        let packets = encode_revolution(&firings, 1800, 1_000_000, ReturnMode::Strongest);
        assert_eq!(packets.len(), 75);
        let receive = 1_764_997_201_005_000_000; // 1.005 s past an hour: just after the first packet
        let mut out = Vec::new();
        let mut dec = Vlp16;
        for p in &packets {
            dec.decode(p, receive, &mut out).unwrap();
        }
        assert_eq!(out.len(), firings.len());
        for (r, f) in out.iter().zip(&firings) {
            assert_eq!(r.ring, f.ring);
            assert!((f64::from(r.range_m) - f.range_m).abs() <= 0.001 + 1e-6);
            assert!((r.intensity - f32::from(f.intensity)).abs() < 1e-6);
            // Column azimuth (counter-clockwise) within the firing-time interpolation.
            let want = (TAU - f.column as f64 * TAU / 1800.0).rem_euclid(TAU);
            let d = (f64::from(r.azimuth_rad) - want + TAU / 2.0).rem_euclid(TAU) - TAU / 2.0;
            assert!(
                d.abs() < 0.2_f64.to_radians(),
                "column {} off by {d}",
                f.column
            );
        }
        // Times: µs past the hour placed in the receive time's hour, increasing.
        assert!(
            out.windows(2)
                .all(|w| w[0].time_unix_ns < w[1].time_unix_ns)
        );
        let hour = receive.div_euclid(HOUR_NS) * HOUR_NS;
        assert_eq!(
            out[0].time_unix_ns,
            hour + 1_000_000_000 + laser_of_ring(0) as i64 * FIRING_NS
        );
    }

    #[test]
    fn dual_mode_gives_both_returns_at_one_firing_time() {
        let firings = [
            Firing {
                ring: 3,
                column: 10,
                range_m: 4.0,
                intensity: 50,
                last_range_m: Some(6.0),
            },
            Firing {
                ring: 5,
                column: 20,
                range_m: 3.0,
                intensity: 50,
                last_range_m: None,
            },
        ];
        let packets = encode_revolution(&firings, 1800, 0, ReturnMode::Dual);
        assert_eq!(packets.len(), 150);
        let mut out = Vec::new();
        for p in &packets {
            Vlp16.decode(p, 0, &mut out).unwrap();
        }
        assert_eq!(out.len(), 3, "{out:?}");
        let (last, strongest) = (out[0], out[1]);
        assert_eq!(
            (last.kind, strongest.kind, out[2].kind),
            (ReturnKind::Last, ReturnKind::Strongest, ReturnKind::Both)
        );
        assert!((last.range_m - 6.0).abs() < 1e-3 && (strongest.range_m - 4.0).abs() < 1e-3);
        assert_eq!(last.time_unix_ns, strongest.time_unix_ns);
        assert!((last.azimuth_rad - strongest.azimuth_rad).abs() < 1e-6);
    }

    proptest::proptest! {
        /// Any 1206 bytes with a valid trailer decode or fail, never panic,
        /// and every return they give is finite.
        #[test]
        fn arbitrary_packets_never_panic(mut p in proptest::collection::vec(proptest::num::u8::ANY, PACKET_BYTES), mode in 0x37_u8..=0x39, receive in proptest::num::i64::ANY) {
            p[1204] = mode;
            p[1205] = PRODUCT_VLP16;
            for b in 0..BLOCKS {
                p[b * BLOCK_BYTES..b * BLOCK_BYTES + 2].copy_from_slice(&BLOCK_FLAG.to_le_bytes());
            }
            let mut out = Vec::new();
            Vlp16.decode(&p, receive, &mut out).unwrap();
            proptest::prop_assert!(out.iter().all(|r| r.x_m.is_finite() && r.y_m.is_finite() && r.z_m.is_finite()));
        }

        #[test]
        fn arbitrary_captures_never_panic(data in proptest::collection::vec(proptest::num::u8::ANY, 0..2000)) {
            let mut file = 0xa1b2_c3d4_u32.to_le_bytes().to_vec();
            file.extend(&data);
            let _ = super::super::pcap::read_udp(&file[..]);
        }
    }

    #[test]
    fn foreign_packets_are_named_errors() {
        let mut p = encode_revolution(&[], 1800, 0, ReturnMode::Strongest)[0];
        let mut out = Vec::new();
        assert!(matches!(
            Vlp16.decode(&p[..100], 0, &mut out),
            Err(PacketError::Size { .. })
        ));
        p[1205] = 0x28;
        assert!(matches!(
            Vlp16.decode(&p, 0, &mut out),
            Err(PacketError::Product { .. })
        ));
        p[1205] = PRODUCT_VLP16;
        p[1204] = 0x11;
        assert!(matches!(
            Vlp16.decode(&p, 0, &mut out),
            Err(PacketError::ReturnMode { .. })
        ));
        p[1204] = 0x37;
        p[300] = 0;
        assert!(matches!(
            Vlp16.decode(&p, 0, &mut out),
            Err(PacketError::Flag { block: 3, .. })
        ));
    }
}
