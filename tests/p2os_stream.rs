//! The streaming decoder against 100 000 seeded random byte streams: valid packets mixed with garbage,
//! fake headers, truncated packets and bit flips, fed in random chunk sizes.
//!
//! Truth is twofold: the generator knows which packets it left intact, and an independent slice-based
//! reference decoder (written here, O(n·count), no state machine) gives the exact drop counters. A
//! stream where corruption happened, by a 1-in-65 536 coincidence, to form a valid packet is detected
//! by the reference decoder; there the streaming decoder must still agree with the reference.

use agvd::clock::Time;
use agvd::p2os::packet::{DecodeEvent, DecodeStats, EncodedPacket, StreamDecoder};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// The test's generator: xoshiro256++ (`rand_xoshiro`), with the draws the streams are made of.
struct Gen(Xoshiro256PlusPlus);
impl Gen {
    fn new(seed: u64) -> Gen {
        Gen(Xoshiro256PlusPlus::seed_from_u64(seed))
    }
    fn next(&mut self) -> u64 {
        self.0.next_u64()
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn byte(&mut self) -> u8 {
        self.next() as u8
    }
    /// A byte that is never 0xFA (so it cannot start a header).
    fn clean_byte(&mut self) -> u8 {
        loop {
            let b = self.byte();
            if b != 0xFA {
                return b;
            }
        }
    }
}

/// Independent checksum: sum of big-endian 16-bit words, odd last byte XORed into the low byte.
fn ref_checksum(b: &[u8]) -> u16 {
    let mut sum: u32 = 0;
    let mut i = 0;
    while i + 1 < b.len() {
        sum = (sum + ((b[i] as u32) << 8) + b[i + 1] as u32) & 0xFFFF;
        i += 2;
    }
    if i < b.len() {
        sum ^= b[i] as u32;
    }
    sum as u16
}

type Pkt = (u8, Vec<u8>);

/// The reference decoder over a whole stream.
fn reference(s: &[u8]) -> (Vec<Pkt>, DecodeStats) {
    let mut out = Vec::new();
    let mut st = DecodeStats::default();
    let mut i = 0;
    while i < s.len() {
        if s[i] != 0xFA || i + 1 >= s.len() || s[i + 1] != 0xFB {
            st.garbage_bytes += 1;
            i += 1;
            continue;
        }
        if i + 2 >= s.len() {
            st.truncated += 1;
            i += 2;
            continue;
        }
        let c = s[i + 2] as usize;
        if !(3..=200).contains(&c) {
            st.bad_count += 1;
            i += 2;
            continue;
        }
        let end = i + 3 + c;
        if end > s.len() {
            st.truncated += 1;
            i += 2;
            continue;
        }
        let body = &s[i + 3..end - 2];
        let got = ((s[end - 2] as u16) << 8) | s[end - 1] as u16;
        if ref_checksum(body) == got {
            out.push((body[0], body[1..].to_vec()));
            st.packets += 1;
            i = end;
            continue;
        }
        if s[i + 3..end].windows(2).any(|w| w == [0xFA, 0xFB]) {
            st.truncated += 1;
        } else {
            st.bad_checksum += 1;
        }
        i += 2;
    }
    (out, st)
}

struct Stream {
    bytes: Vec<u8>,
    intact: Vec<Pkt>,
    /// Candidates that must each cost at least one counted drop.
    min_drops: u64,
}

fn gen_packet(rng: &mut Gen, clean: bool) -> Pkt {
    let len = if rng.below(10) == 0 {
        rng.below(198) as usize
    } else {
        rng.below(40) as usize
    };
    let kind = if clean { rng.clean_byte() } else { rng.byte() };
    let data = (0..len)
        .map(|_| if clean { rng.clean_byte() } else { rng.byte() })
        .collect();
    (kind, data)
}

fn gen_stream(rng: &mut Gen) -> Stream {
    let clean = rng.below(2) == 0;
    let mut s = Stream {
        bytes: Vec::new(),
        intact: Vec::new(),
        min_drops: 0,
    };
    let items = 1 + rng.below(8);
    for _ in 0..items {
        match rng.below(10) {
            0..=3 => {
                let p = gen_packet(rng, clean);
                s.bytes
                    .extend_from_slice(EncodedPacket::encode(p.0, &p.1).unwrap().as_bytes());
                s.intact.push(p);
            }
            4 | 5 => {
                let n = 1 + rng.below(24);
                for _ in 0..n {
                    let b = if clean { rng.clean_byte() } else { rng.byte() };
                    s.bytes.push(b);
                }
            }
            6 => {
                // A fake header whose count is out of range.
                let c = match rng.below(2) {
                    0 => rng.below(3) as u8,
                    _ => 201 + rng.below(55) as u8,
                };
                s.bytes.extend_from_slice(&[0xFA, 0xFB, c]);
                s.min_drops += 1;
            }
            7 => {
                // One bit flipped after the count byte: always caught by the checksum.
                let p = gen_packet(rng, clean);
                let mut f = EncodedPacket::encode(p.0, &p.1)
                    .unwrap()
                    .as_bytes()
                    .to_vec();
                let at = 3 + rng.below(f.len() as u64 - 3) as usize;
                f[at] ^= 1 << rng.below(8);
                s.bytes.extend_from_slice(&f);
                s.min_drops += 1;
            }
            8 => {
                // Truncated after at least the header: cut at 2..len-1.
                let p = gen_packet(rng, clean);
                let f = EncodedPacket::encode(p.0, &p.1)
                    .unwrap()
                    .as_bytes()
                    .to_vec();
                let cut = 2 + rng.below(f.len() as u64 - 2) as usize;
                s.bytes.extend_from_slice(&f[..cut]);
                s.min_drops += 1;
            }
            _ => {
                // The header itself damaged: the packet becomes garbage (not a counted packet drop).
                let p = gen_packet(rng, clean);
                let mut f = EncodedPacket::encode(p.0, &p.1)
                    .unwrap()
                    .as_bytes()
                    .to_vec();
                f[rng.below(2) as usize] ^= 0x04;
                s.bytes.extend_from_slice(&f);
            }
        }
    }
    s
}

fn run_streaming(bytes: &[u8], rng: &mut Gen) -> (Vec<Pkt>, DecodeStats) {
    let mut d = StreamDecoder::default();
    let mut out = Vec::new();
    let mut pos = 0;
    let mut t = 0u64;
    while pos < bytes.len() {
        let n = (1 + rng.below(64) as usize).min(bytes.len() - pos);
        for ev in d.events(Time::from_millis(t), &bytes[pos..pos + n]) {
            if let DecodeEvent::Packet { packet, .. } = ev {
                out.push((packet.kind(), packet.data().to_vec()));
            }
        }
        pos += n;
        t += 1;
    }
    for ev in d.finish() {
        if let DecodeEvent::Packet { packet, .. } = ev {
            out.push((packet.kind(), packet.data().to_vec()));
        }
    }
    assert_eq!(d.buffered(), 0);
    (out, d.stats())
}

#[test]
fn hundred_thousand_random_streams() {
    let mut rng = Gen::new(0xA6D_2024);
    let mut chunk_rng = Gen::new(0xC0FFEE);
    let mut coincidences = 0u32;
    let mut total_intact = 0u64;
    let mut total_bytes = 0u64;
    for i in 0..100_000 {
        let s = gen_stream(&mut rng);
        let (got, st) = run_streaming(&s.bytes, &mut chunk_rng);
        let (want, ref_st) = reference(&s.bytes);
        // The streaming decoder is exactly the reference, packets and every counter.
        assert_eq!(got, want, "stream {i}: packets differ from the reference");
        assert_eq!(st, ref_st, "stream {i}: counters differ from the reference");
        // Every byte is accounted for.
        let pkt_bytes: u64 = got.iter().map(|p| 5 + p.1.len() as u64 + 1).sum();
        assert!(st.garbage_bytes + pkt_bytes <= s.bytes.len() as u64);
        if want != s.intact {
            // Corruption formed a valid packet by coincidence; the reference sees the same.
            coincidences += 1;
            continue;
        }
        // Every intact packet recovered, in order, nothing else; every corruption counted.
        assert!(
            st.dropped() >= s.min_drops,
            "stream {i}: {} drops counted, at least {} corrupted candidates",
            st.dropped(),
            s.min_drops
        );
        total_intact += s.intact.len() as u64;
        total_bytes += s.bytes.len() as u64;
    }
    assert!(
        coincidences <= 20,
        "{coincidences} coincidental valid packets"
    );
    assert!(total_intact > 100_000, "{total_intact}");
    assert!(total_bytes > 10_000_000, "{total_bytes}");
}

#[test]
fn truncated_packet_followed_by_valid_is_recovered_and_classified() {
    let a = EncodedPacket::encode(0x32, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
    let b = EncodedPacket::encode(0x0B, &[0x3B, 0xC8, 0x00]).unwrap();
    let mut bytes = a.as_bytes()[..6].to_vec();
    bytes.extend_from_slice(b.as_bytes());
    bytes.extend_from_slice(b.as_bytes());
    let mut d = StreamDecoder::default();
    let got: Vec<_> = d.decode(Time::ZERO, &bytes).collect();
    assert_eq!(got.len(), 2);
    assert_eq!(d.stats().truncated, 1);
    assert_eq!(d.stats().bad_checksum, 0);
}

#[test]
fn header_bytes_inside_valid_data_do_not_split_it() {
    // L VEL = −1030 is FA FB little-endian: a valid packet may carry the header pattern.
    let a = EncodedPacket::encode(0x32, &[0xFA, 0xFB, 0x06, 0x00, 0xFA, 0xFB]).unwrap();
    let mut d = StreamDecoder::default();
    let got: Vec<_> = d.decode(Time::ZERO, a.as_bytes()).collect();
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].data(), &[0xFA, 0xFB, 0x06, 0x00, 0xFA, 0xFB]);
    // Corrupt its checksum: the inner headers are rescanned and counted, nothing is accepted.
    let mut b = a.as_bytes().to_vec();
    let n = b.len();
    b[n - 1] ^= 1;
    let mut d = StreamDecoder::default();
    assert_eq!(d.decode(Time::ZERO, &b).count(), 0);
    assert!(d.finish().count() > 0);
    assert_eq!(reference(&b).1, d.stats());
    assert!(d.stats().dropped() >= 1);
}
