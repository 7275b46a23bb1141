//! Criterion benches of the robot link's hot paths: the stream decoder over the AMRISim capture (4361
//! bytes, 49 SIPs of 16 readings), fed whole and byte by byte, and the SIP decode + odometry update of
//! one captured SIP.

use agvd::clock::Time;
use agvd::p2os::RobotParams;
use agvd::p2os::packet::StreamDecoder;
use agvd::p2os::sip::{Odometry, Sip};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;

fn capture() -> Vec<u8> {
    std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/p2os/amrisim-idle-sips.bin"
    ))
    .unwrap_or_default()
}

fn bench(c: &mut Criterion) {
    let bytes = capture();
    let mut g = c.benchmark_group("stream_decoder");
    g.throughput(Throughput::Bytes(bytes.len() as u64));
    g.bench_function("capture_whole", |b| {
        b.iter(|| {
            let mut d = StreamDecoder::default();
            let n = d.decode(Time::ZERO, black_box(&bytes)).count();
            black_box(n)
        })
    });
    g.bench_function("capture_byte_by_byte", |b| {
        b.iter(|| {
            let mut d = StreamDecoder::default();
            let mut n = 0;
            for byte in black_box(&bytes) {
                n += d.decode(Time::ZERO, std::slice::from_ref(byte)).count();
            }
            black_box(n)
        })
    });
    g.finish();
    let mut d = StreamDecoder::default();
    let first = d.decode(Time::ZERO, &bytes).next();
    let robot = RobotParams::p2de();
    if let Some(p) = first {
        c.bench_function("sip_decode_and_odometry", |b| {
            let mut odo = Odometry::new();
            b.iter(|| {
                let s = Sip::decode(black_box(&p)).map(|s| odo.update(&s, &robot));
                black_box(s.is_ok())
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
