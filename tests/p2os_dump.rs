//! The `agvd decode` tool's library side on the AMRISim capture, raw and as hex, on a damaged copy and
//! on AMRISim's CONFIG reply.

use agvd::p2os::dump::decode_dump;
use agvd::p2os::robot::RobotParams;

fn run(input: &[u8], hex: bool) -> (String, agvd::p2os::DecodeStats) {
    let mut out = Vec::new();
    let s = decode_dump(input, hex, &RobotParams::p2de(), &mut out).unwrap();
    (String::from_utf8(out).unwrap(), s)
}

#[test]
fn capture_decodes_one_line_per_packet() {
    let bytes = std::fs::read("fixtures/p2os/amrisim-idle-sips.bin").unwrap();
    let (out, s) = run(&bytes, false);
    assert_eq!((s.packets, s.dropped(), s.garbage_bytes), (49, 0, 0));
    let lines: Vec<&str> = out.lines().collect();
    // Two lines per packet (bytes, then meaning) and the summary.
    assert_eq!(lines.len(), 49 * 2 + 1);
    assert!(lines[0].starts_with("@000000 ok      FA FB 56 32 00 00"));
    assert!(
        lines[1].starts_with(
            "        robot SIP 0x32 x=0 y=0 th=0 L=0 R=0 battery=13.0V flags=0x001F stall_bumpers=0x0000 sonar[16] 0=864mm 1="
        ),
        "{}",
        lines[1]
    );
    assert!(lines[1].contains(" 7=844mm "), "{}", lines[1]);
    assert!(
        lines[1]
            .contains("trailing: battery10=130 charge=0 rotvel=0.0deg/s faults=0x0000 +4 bytes")
    );
    assert!(lines[2].starts_with("@000089 ok"));
    assert_eq!(
        lines[98],
        "summary: 4361 bytes, 49 packets ok, 0 dropped (bad checksum 0, truncated 0, bad count 0), 0 garbage bytes"
    );
    // The same capture as a hex dump gives the same packet lines.
    let hex: String = bytes
        .chunks(16)
        .map(|c| {
            c.iter()
                .map(|b| format!("{b:02x}"))
                .collect::<Vec<_>>()
                .join(" ")
                + "\n"
        })
        .collect();
    let (out_hex, s_hex) = run(hex.as_bytes(), true);
    assert_eq!(s_hex, s);
    assert_eq!(out_hex, out);
}

#[test]
fn damaged_capture_reports_each_drop() {
    let mut bytes = std::fs::read("fixtures/p2os/amrisim-idle-sips.bin").unwrap();
    bytes[89 * 3 + 20] ^= 0x10; // a data byte of SIP 3: bad checksum
    bytes.truncate(89 * 49 - 30); // the last SIP cut short
    bytes.splice(89 * 10..89 * 10, [0x55, 0xAA, 0x00]); // garbage before SIP 10
    let (out, s) = run(&bytes, false);
    assert_eq!(s.packets, 47);
    assert_eq!(s.bad_checksum, 1);
    assert_eq!(s.truncated, 1);
    // The rest of the bad-checksum SIP (87 bytes after its header) and of the truncated one (57).
    assert_eq!(s.garbage_bytes, 3 + 87 + 57);
    assert!(out.contains("@000267 DROPPED bad checksum"), "{out}");
    assert!(out.contains("@000890 garbage 3 bytes"), "{out}");
    assert!(
        out.contains("DROPPED truncated (type/command 0x32)"),
        "{out}"
    );
    assert!(out.ends_with("summary: 4334 bytes, 47 packets ok, 2 dropped (bad checksum 1, truncated 1, bad count 0), 147 garbage bytes\n"), "{out}");
}

#[test]
fn amrisim_config_reply_is_summarised() {
    // AMRISim's CONFIG reply for p2de (/work/research/amrisim.md §3).
    let hex = "FA FB 79 20 50 69 6F 6E 65 65 72 00 70 32 64 65 00 53 49 4D 00 00 0F 27 0F 27 0F 27 0F 27 90 01
        41 4D 52 49 53 69 6D 00 64 00 00 00 00 01 00 01 00 00 00 00 D0 07 00 00 00 00 00 00 00 00 00 96
        00 B8 0B 64 00 64 00 00 00 00 00 00 00 2C 01 2C 01 00 00 00 00 00 00 00 00 00 00 02 00 00 00 00
        00 00 00 00 00 53 2E 30 00 00 00 00 00 00 0F 27 0F 27 00 00 00 00 00 00 00 00 7F 5F";
    let (out, s) = run(hex.as_bytes(), true);
    assert_eq!((s.packets, s.dropped()), (1, 0));
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(
        lines[1],
        "        robot CONFIG type=\"Pioneer\" subtype=\"p2de\" serial=\"SIM\" name=\"AMRISim\" \
         firmware=\"S.0\" sip=100ms watchdog=2000ms TransVelTop=9999 RotVelTop=9999 TransVelMax=3000 \
         RotVelMax=150 TransAccel=300 TransDecel=300 RotAccel=100 RotDecel=100 autobaud=2 (118 data bytes)"
    );
}
