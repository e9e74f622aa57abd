//! Classic pcap captures (`tcpdump -w`, Wireshark "pcap") of LiDAR UDP
//! traffic: reading the UDP payloads to one port, and writing them (for
//! tests and `corridor sim export-pcap`). Link types: Ethernet (with 802.1Q
//! tags), Linux cooked (SLL) and raw IPv4; micro- and nanosecond files of
//! either byte order. pcapng is not read: `editcap -F pcap` converts it.

use std::io::{Read, Write};

#[derive(Debug, thiserror::Error)]
pub enum PcapError {
    #[error("reading the capture: {0}")]
    Io(#[from] std::io::Error),
    #[error(
        "not a classic pcap file (magic {0:#010x}); pcapng can be converted with `editcap -F pcap`"
    )]
    Magic(u32),
    #[error("unsupported link type {0} (Ethernet, Linux cooked and raw IPv4 are read)")]
    LinkType(u32),
    #[error("record {index} claims {len} bytes (snap length {snaplen})")]
    Record { index: u64, len: u32, snaplen: u32 },
}

const LINK_ETHERNET: u32 = 1;
const MAX_SNAPLEN: u32 = 262_144;
const LINK_RAW: u32 = 101;
const LINK_SLL: u32 = 113;

/// One UDP datagram of a capture.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Datagram {
    pub time_unix_ns: i64,
    pub dst_port: u16,
    pub payload: Vec<u8>,
}

/// Reads every IPv4/UDP datagram of a capture (others are skipped).
///
/// # Errors
/// A file that is not classic pcap, or a truncated one.
pub fn read_udp(input: impl Read) -> Result<Vec<Datagram>, PcapError> {
    PcapReader::new(input)?.collect()
}

/// The UDP datagrams of a capture, one record at a time (a capture is never
/// held in memory whole).
#[derive(Debug)]
pub struct PcapReader<R> {
    input: R,
    big: bool,
    nanos: bool,
    snaplen: u32,
    link: u32,
    index: u64,
    done: bool,
}

impl<R: Read> PcapReader<R> {
    /// Reads the file header.
    ///
    /// # Errors
    /// Not classic pcap, or a link type not read here.
    pub fn new(mut input: R) -> Result<Self, PcapError> {
        let mut head = [0_u8; 24];
        input.read_exact(&mut head)?;
        let magic = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
        let (big, nanos) = match magic {
            0xa1b2_c3d4 => (false, false),
            0xa1b2_3c4d => (false, true),
            0xd4c3_b2a1 => (true, false),
            0x4d3c_b2a1 => (true, true),
            m => return Err(PcapError::Magic(m)),
        };
        let mut r = Self {
            input,
            big,
            nanos,
            snaplen: 0,
            link: 0,
            index: 0,
            done: false,
        };
        // A record is at most one frame: a corrupt header cannot make us
        // allocate more than the largest snap length tools write (256 KiB).
        r.snaplen = r.u32_of(&head[16..20]).clamp(65_535, MAX_SNAPLEN);
        r.link = r.u32_of(&head[20..24]);
        if ![LINK_ETHERNET, LINK_RAW, LINK_SLL].contains(&r.link) {
            return Err(PcapError::LinkType(r.link));
        }
        Ok(r)
    }

    fn u32_of(&self, b: &[u8]) -> u32 {
        let a = [b[0], b[1], b[2], b[3]];
        if self.big {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        }
    }

    fn next_record(&mut self) -> Result<Option<Datagram>, PcapError> {
        loop {
            let mut rec = [0_u8; 16];
            match self.input.read_exact(&mut rec) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
                Err(e) => return Err(e.into()),
            }
            let (sec, frac, len) = (
                self.u32_of(&rec[0..4]),
                self.u32_of(&rec[4..8]),
                self.u32_of(&rec[8..12]),
            );
            if len > self.snaplen {
                return Err(PcapError::Record {
                    index: self.index,
                    len,
                    snaplen: self.snaplen,
                });
            }
            let mut frame = vec![0_u8; len as usize];
            self.input.read_exact(&mut frame)?;
            self.index += 1;
            let time_unix_ns = i64::from(sec) * 1_000_000_000
                + i64::from(frac) * if self.nanos { 1 } else { 1000 };
            if let Some((dst_port, payload)) = udp_of(&frame, self.link) {
                return Ok(Some(Datagram {
                    time_unix_ns,
                    dst_port,
                    payload: payload.to_vec(),
                }));
            }
        }
    }
}

impl<R: Read> Iterator for PcapReader<R> {
    type Item = Result<Datagram, PcapError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let r = self.next_record().transpose();
        if !matches!(r, Some(Ok(_))) {
            self.done = true;
        }
        r
    }
}

/// The destination port and payload of an IPv4/UDP frame.
fn udp_of(frame: &[u8], link: u32) -> Option<(u16, &[u8])> {
    let ip = match link {
        LINK_RAW => frame,
        LINK_SLL => {
            let ethertype = u16::from_be_bytes([*frame.get(14)?, *frame.get(15)?]);
            (ethertype == 0x0800).then_some(frame.get(16..)?)?
        }
        _ => {
            let mut at = 12;
            let mut ethertype = u16::from_be_bytes([*frame.get(at)?, *frame.get(at + 1)?]);
            while ethertype == 0x8100 || ethertype == 0x88a8 {
                at += 4;
                ethertype = u16::from_be_bytes([*frame.get(at)?, *frame.get(at + 1)?]);
            }
            (ethertype == 0x0800).then_some(frame.get(at + 2..)?)?
        }
    };
    let version_ihl = *ip.first()?;
    if version_ihl >> 4 != 4 || *ip.get(9)? != 17 {
        return None;
    }
    // Fragments other than the first carry no UDP header.
    let frag = u16::from_be_bytes([*ip.get(6)?, *ip.get(7)?]) & 0x1fff;
    if frag != 0 {
        return None;
    }
    let udp = ip.get(usize::from(version_ihl & 0x0f) * 4..)?;
    let dst_port = u16::from_be_bytes([*udp.get(2)?, *udp.get(3)?]);
    let len = usize::from(u16::from_be_bytes([*udp.get(4)?, *udp.get(5)?]));
    Some((dst_port, udp.get(8..len.max(8))?))
}

/// Writes datagrams as an Ethernet/IPv4/UDP capture (microsecond stamps),
/// from 192.168.1.201:2368 to 255.255.255.255 (a Velodyne's defaults) unless
/// the datagram names another destination port.
///
/// # Errors
/// When writing fails.
pub fn write_udp(mut out: impl Write, datagrams: &[Datagram]) -> Result<(), std::io::Error> {
    let mut head = Vec::with_capacity(24);
    head.extend(0xa1b2_c3d4_u32.to_le_bytes());
    head.extend(2_u16.to_le_bytes());
    head.extend(4_u16.to_le_bytes());
    head.extend(0_i32.to_le_bytes());
    head.extend(0_u32.to_le_bytes());
    head.extend(65_535_u32.to_le_bytes());
    head.extend(LINK_ETHERNET.to_le_bytes());
    out.write_all(&head)?;
    for d in datagrams {
        let udp_len = 8 + d.payload.len();
        let ip_len = 20 + udp_len;
        let mut f = Vec::with_capacity(14 + ip_len);
        f.extend([0xff; 6]);
        f.extend([0x60, 0x76, 0x88, 0x00, 0x00, 0x01]);
        f.extend(0x0800_u16.to_be_bytes());
        let mut ip = [0_u8; 20];
        ip[0] = 0x45;
        ip[2..4].copy_from_slice(&(ip_len as u16).to_be_bytes());
        ip[8] = 64;
        ip[9] = 17;
        ip[12..16].copy_from_slice(&[192, 168, 1, 201]);
        ip[16..20].copy_from_slice(&[255, 255, 255, 255]);
        let sum = ip
            .chunks(2)
            .map(|c| u32::from(u16::from_be_bytes([c[0], c[1]])))
            .sum::<u32>();
        let folded = (sum & 0xffff) + (sum >> 16);
        let checksum = !(((folded & 0xffff) + (folded >> 16)) as u16);
        ip[10..12].copy_from_slice(&checksum.to_be_bytes());
        f.extend(ip);
        f.extend(2368_u16.to_be_bytes());
        f.extend(d.dst_port.to_be_bytes());
        f.extend((udp_len as u16).to_be_bytes());
        f.extend(0_u16.to_be_bytes());
        f.extend(&d.payload);
        let t = d.time_unix_ns.max(0);
        let mut rec = Vec::with_capacity(16);
        rec.extend(((t / 1_000_000_000) as u32).to_le_bytes());
        rec.extend((((t % 1_000_000_000) / 1000) as u32).to_le_bytes());
        rec.extend((f.len() as u32).to_le_bytes());
        rec.extend((f.len() as u32).to_le_bytes());
        out.write_all(&rec)?;
        out.write_all(&f)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn datagrams_round_trip_and_foreign_files_are_refused() {
        let d = vec![
            Datagram {
                time_unix_ns: 1_700_000_000_123_456_000,
                dst_port: 2368,
                payload: vec![1, 2, 3],
            },
            Datagram {
                time_unix_ns: 1_700_000_000_223_456_000,
                dst_port: 8308,
                payload: vec![9; 512],
            },
        ];
        let mut file = Vec::new();
        write_udp(&mut file, &d).unwrap();
        assert_eq!(read_udp(&file[..]).unwrap(), d);
        assert!(matches!(
            read_udp(&b"\x0a\x0d\x0d\x0a________________________"[..]),
            Err(PcapError::Magic(_))
        ));
        // A record cut short is an error, not a silent end.
        assert!(read_udp(&file[..file.len() - 10]).is_err());
    }
}
