//! No allocation per byte or per SIP in the hot paths: a counting global allocator (counting only on
//! the thread that asks) around the stream decoder fed byte by byte, and around the link and emulator
//! in steady state (SIPs with sonar, commands, keep-alive) after a warm-up.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use agvd::clock::Time;
use agvd::p2os::emulator::{Emulator, EmulatorParams};
use agvd::p2os::link::{Link, LinkParams, P2osEvent};
use agvd::p2os::packet::StreamDecoder;
use agvd::p2os::robot::RobotConfig;
use agvd::p2os::transport::{Transport, mock_pair};

mod corridor_common;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<T>(f: impl FnOnce() -> T) -> (T, u64) {
    ALLOCS.with(|a| a.set(0));
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCS.with(Cell::get))
}

#[test]
fn the_counter_sees_allocations() {
    let (v, allocs) = counted(|| std::hint::black_box(vec![1u8; 10]));
    assert_eq!(v.len(), 10);
    assert_eq!(allocs, 1);
}

#[test]
fn decoder_byte_by_byte_allocates_nothing() {
    let bytes = std::fs::read("fixtures/p2os/amrisim-idle-sips.bin").unwrap();
    let mut d = StreamDecoder::default();
    let (n, allocs) = counted(|| {
        let mut n = 0;
        for b in &bytes {
            n += d.decode(Time::ZERO, std::slice::from_ref(b)).count();
        }
        n
    });
    assert_eq!(n, 49);
    assert_eq!(allocs, 0);
}

#[test]
fn link_and_emulator_steady_state_allocate_nothing() {
    let (link_end, mut robot_end, _ctl) = mock_pair();
    let params = LinkParams {
        read_timeout_ms: 0,
        ..LinkParams::default()
    };
    let mut link = Link::connect(
        Box::new(link_end),
        &RobotConfig::default(),
        &params,
        Time::ZERO,
    );
    let mut emu = Emulator::new(
        corridor_common::corridor(0.1, 0.0),
        EmulatorParams::default(),
        Time::ZERO,
    );
    let mut events: Vec<P2osEvent> = Vec::with_capacity(16);
    let mut out = Vec::with_capacity(4096);
    let mut buf = [0u8; 2048];
    let mut t = Time::ZERO;
    let mut sips = 0u64;
    let mut tick = |n: u64, command: bool, link: &mut Link, sips: &mut u64| {
        for k in 0..n {
            t += Duration::from_millis(10);
            let m = robot_end.read(&mut buf, Duration::ZERO).unwrap_or(0);
            out.clear();
            emu.handle(t, &buf[..m], &mut out);
            let _ = robot_end.write_all(&out);
            events.clear();
            link.poll(t, &mut events);
            *sips += events
                .iter()
                .filter(|e| matches!(e, P2osEvent::Robot(_)))
                .count() as u64;
            if command && k % 20 == 0 {
                link.command(0.2, if k % 40 == 0 { 0.05 } else { -0.05 }, t);
            }
        }
    };
    // Warm-up: connect (the robot name is a String, once), fill the queues to their working sizes.
    tick(300, true, &mut link, &mut sips);
    assert!(link.is_running());
    let before = sips;
    let ((), allocs) = counted(|| tick(1000, true, &mut link, &mut sips));
    assert!(sips - before >= 95, "{} SIPs", sips - before);
    assert_eq!(allocs, 0, "allocations in 10 s of steady state");
}
