//! The CONFIG packet (0x20) against independent truths: AMRISim's reply as computed from its source,
//! field offsets summed by hand from ARIA's field list, round trips, limits and totality.

use agvd::clock::Time;
use agvd::p2os::config_packet::{AMRISIM_LAST_FIELD, ConfigPacket, ConfigPacketError, FIELD_COUNT};
use agvd::p2os::dump::parse_hex;
use agvd::p2os::packet::MAX_DATA;
use agvd::p2os::{Packet, StreamDecoder};
use proptest::prelude::*;

/// AMRISim's CONFIG reply for p2de with default settings, from /work/research/amrisim.md §3 (built
/// from `EmulatePioneer::handleCommand`, `case ArCommands::CONFIG`, with the ARIA checksum).
const AMRISIM_P2DE_CONFIG: &str = "
FA FB 79 20 50 69 6F 6E 65 65 72 00 70 32 64 65 00 53 49 4D 00 00 0F 27 0F 27 0F 27 0F 27 90 01
41 4D 52 49 53 69 6D 00 64 00 00 00 00 01 00 01 00 00 00 00 D0 07 00 00 00 00 00 00 00 00 00 96
00 B8 0B 64 00 64 00 00 00 00 00 00 00 2C 01 2C 01 00 00 00 00 00 00 00 00 00 00 02 00 00 00 00
00 00 00 00 00 53 2E 30 00 00 00 00 00 00 0F 27 0F 27 00 00 00 00 00 00 00 00 7F 5F";

fn amrisim_bytes() -> Vec<u8> {
    parse_hex(AMRISIM_P2DE_CONFIG).unwrap()
}

/// The one packet of `bytes`, through the stream decoder (framing and checksum checked).
fn only_packet(bytes: &[u8]) -> Packet {
    let mut d = StreamDecoder::default();
    let packets: Vec<Packet> = d.decode(Time::ZERO, bytes).collect();
    assert_eq!(d.finish().count(), 0);
    let s = d.stats();
    assert_eq!(
        (s.packets, s.dropped(), s.garbage_bytes),
        (1, 0, 0),
        "{s:?}"
    );
    assert_eq!(packets.len(), 1);
    packets[0]
}

/// What AMRISim sets (amrisim.md §3), everything else at its default.
fn amrisim_values() -> ConfigPacket {
    ConfigPacket {
        robot_type: "Pioneer".into(),
        subtype: "p2de".into(),
        serial_number: "SIM".into(),
        rot_vel_top: 9999,
        trans_vel_top: 9999,
        rot_accel_top: 9999,
        trans_accel_top: 9999,
        pwm_max: 400,
        name: "AMRISim".into(),
        sip_cycle_time: 100,
        front_sonar: 1,
        rear_sonar: 1,
        watchdog: 2000,
        rot_vel_max: 150,
        trans_vel_max: 3000,
        rot_accel: 100,
        rot_decel: 100,
        trans_accel: 300,
        trans_decel: 300,
        reset_baud: 2,
        firmware_version: "S.0".into(),
        lat_vel_top: 9999,
        lat_accel_top: 9999,
        ..ConfigPacket::default()
    }
}

#[test]
fn decodes_amrisim_reply() {
    let bytes = amrisim_bytes();
    assert_eq!(bytes.len(), 124);
    let p = only_packet(&bytes);
    assert_eq!(p.kind(), 0x20);
    assert_eq!(p.data().len(), 118);
    let c = ConfigPacket::decode(&p).unwrap();
    // Every field AMRISim sets, one by one.
    assert_eq!(c.robot_type, "Pioneer");
    assert_eq!(c.subtype, "p2de");
    assert_eq!(c.serial_number, "SIM");
    assert_eq!(c.at_flag, 0);
    assert_eq!(
        (
            c.rot_vel_top,
            c.trans_vel_top,
            c.rot_accel_top,
            c.trans_accel_top
        ),
        (9999, 9999, 9999, 9999)
    );
    assert_eq!(c.pwm_max, 400);
    assert_eq!(c.name, "AMRISim");
    assert_eq!(c.sip_cycle_time, 100);
    assert_eq!((c.host_baud, c.aux1_baud), (0, 0));
    assert_eq!((c.has_gripper, c.front_sonar, c.rear_sonar), (0, 1, 1));
    assert_eq!(c.watchdog, 2000);
    assert_eq!(c.rot_vel_max, 150);
    assert_eq!(c.trans_vel_max, 3000);
    assert_eq!((c.rot_accel, c.rot_decel), (100, 100));
    assert_eq!((c.trans_accel, c.trans_decel), (300, 300));
    assert_eq!(c.reset_baud, 2);
    assert!(c.autobaud());
    assert!(!c.has_gyro());
    assert_eq!(c.firmware_version, "S.0");
    assert_eq!((c.lat_vel_top, c.lat_accel_top), (9999, 9999));
    assert_eq!((c.lat_vel_max, c.lat_accel, c.lat_decel), (0, 0, 0));
    assert_eq!(c.powerbot_charge_threshold, 0);
    // Fields 58–67 are not sent: 0 / "", and ARIA's −128 for HighTemperatureShutdown.
    assert_eq!(c.pdb_port, 0);
    assert_eq!(c.gyro_rate_limit, 0);
    assert_eq!(c.high_temperature_shutdown, -128);
    assert_eq!((c.power_bits, c.battery_type), (0, 0));
    assert_eq!((c.state_of_charge_low, c.state_of_charge_shutdown), (0, 0));
    assert_eq!(c.bootloader_version, "");
    assert_eq!((c.config_flags, c.gyro_fw_version), (0, 0));
    // And every other field is 0 too.
    assert_eq!(
        c,
        ConfigPacket {
            high_temperature_shutdown: -128,
            ..amrisim_values()
        }
    );
}

#[test]
fn field_offsets_are_the_sums_of_aria_field_sizes() {
    let c = ConfigPacket {
        robot_type: "T".into(),
        subtype: "ST".into(),
        serial_number: "SN1".into(),
        name: "N".into(),
        watchdog: 0xA1B2,
        rot_vel_max: 0xC3D4,
        reset_baud: 0xE5,
        firmware_version: "FW".into(),
        high_temperature_shutdown: -2,
        bootloader_version: "BL".into(),
        config_flags: 0x0102_0304,
        gyro_fw_version: -3,
        ..ConfigPacket::default()
    };
    let f = c.encode(FIELD_COUNT).unwrap();
    let data = &f.as_bytes()[4..f.as_bytes().len() - 2];
    // 1 "T\0" 2 + 2 "ST\0" 3 + 3 "SN1\0" 4 + 4 u8 1 + 5–9 5×u16 10 + 10 "N\0" 2 + 11–13 3×u8 3
    // + 14–15 2×u16 4 + 16 u8 1 + 17–18 2×u16 4 = 34.
    assert_eq!(&data[34..36], &[0xB2, 0xA1]); // 19 watchdog
    // 34 + 19 u16 2 + 20 u8 1 + 21–24 4×u16 8 = 45.
    assert_eq!(&data[45..47], &[0xD4, 0xC3]); // 25 rot_vel_max
    // 45 + 25–36 12×u16 24 + 37–40 4×u8 4 = 73.
    assert_eq!(data[73], 0xE5); // 41 reset_baud
    // 73 + 41–42 2×u8 2 + 43 i16 2 + 44–45 2×u8 2 + 46–47 2×u16 4 = 83.
    assert_eq!(&data[83..86], b"FW\0"); // 48 firmware_version
    // 86 + 49–50 2×u16 4 + 51 u8 1 + 52–57 6×u16 12 = 103: the end of AMRISim's form.
    assert_eq!(
        c.encode(AMRISIM_LAST_FIELD).unwrap().as_bytes().len(),
        4 + 103 + 2
    );
    // 103 + 58 u8 1 + 59 u16 2 = 106.
    assert_eq!(data[106], 0xFE); // 60 high_temperature_shutdown, −2
    // 107 + 61 u16 2 + 62 u8 1 + 63–64 2×u16 4 = 114.
    assert_eq!(&data[114..117], b"BL\0"); // 65 bootloader_version
    assert_eq!(&data[117..121], &[0x04, 0x03, 0x02, 0x01]); // 66 config_flags
    assert_eq!(&data[121..123], &[0xFD, 0xFF]); // 67 gyro_fw_version, −3
    assert_eq!(data.len(), 123);
    // Field 67 is the last: nothing is omitted from the full form.
    assert_eq!(ConfigPacket::decode(&only_packet(f.as_bytes())).unwrap(), c);
}

#[test]
fn encodes_amrisim_reply_byte_for_byte() {
    let f = amrisim_values().encode(AMRISIM_LAST_FIELD).unwrap();
    assert_eq!(f.as_bytes(), amrisim_bytes().as_slice());
}

fn p2dx() -> ConfigPacket {
    ConfigPacket::p2dx(
        "agvd-sim", "P2DX", "E-17", 2000, 100, 300, 250, 100, 120, 750, 100,
    )
}

#[test]
fn p2dx_values_and_round_trip() {
    let c = p2dx();
    assert_eq!(c.robot_type, "Pioneer");
    assert_eq!(
        (c.subtype.as_str(), c.serial_number.as_str()),
        ("P2DX", "E-17")
    );
    assert_eq!(c.name, "agvd-sim");
    // ARIA p2dx.p MaxVelocity 2200 mm/s, MaxRVelocity 500 deg/s.
    assert_eq!((c.trans_vel_top, c.rot_vel_top), (2200, 500));
    // The accel tops are the larger of accel and decel.
    assert_eq!((c.trans_accel_top, c.rot_accel_top), (300, 120));
    assert_eq!(c.pwm_max, 1000);
    assert_eq!((c.front_sonar, c.rear_sonar), (1, 1));
    assert_eq!((c.watchdog, c.sip_cycle_time, c.host_baud), (2000, 100, 0));
    assert_eq!((c.trans_accel, c.trans_decel), (300, 250));
    assert_eq!((c.rot_accel, c.rot_decel), (100, 120));
    assert_eq!((c.trans_vel_max, c.rot_vel_max), (750, 100));
    assert_eq!(c.reset_baud, 0);
    assert!(!c.autobaud());
    assert_eq!(c.firmware_version, "agvd-emulator");
    assert_eq!(c.high_temperature_shutdown, 0);
    for n in [FIELD_COUNT, 60] {
        let f = c.encode(n).unwrap();
        assert_eq!(ConfigPacket::decode(&only_packet(f.as_bytes())).unwrap(), c);
    }
    // The short form loses fields 58–67; HighTemperatureShutdown then reads −128.
    let f = c.encode(AMRISIM_LAST_FIELD).unwrap();
    let short = ConfigPacket::decode(&only_packet(f.as_bytes())).unwrap();
    assert_eq!(
        short,
        ConfigPacket {
            high_temperature_shutdown: -128,
            ..c
        }
    );
}

#[test]
fn encode_refuses_what_does_not_fit() {
    // The fixed fields take 106 bytes plus 6 NULs: strings may total 197 − 112 = 85 characters.
    let with_name = |len: usize| ConfigPacket {
        name: "n".repeat(len),
        ..ConfigPacket::default()
    };
    let f = with_name(MAX_DATA - 112).encode(FIELD_COUNT).unwrap();
    assert_eq!(f.as_bytes().len(), 4 + MAX_DATA + 2);
    assert_eq!(
        with_name(MAX_DATA - 111).encode(FIELD_COUNT),
        Err(ConfigPacketError::TooLong { len: MAX_DATA + 1 })
    );
    assert_eq!(
        with_name(500).encode(FIELD_COUNT),
        Err(ConfigPacketError::TooLong { len: 112 + 500 })
    );
    // The same name fits when the trailing fields are left out (fields 58–67: 20 bytes).
    assert!(with_name(MAX_DATA - 111).encode(57).is_ok());
    let nul = ConfigPacket {
        firmware_version: "a\0b".into(),
        ..ConfigPacket::default()
    };
    assert_eq!(
        nul.encode(FIELD_COUNT),
        Err(ConfigPacketError::NulInString {
            field: 48,
            name: "firmware_version"
        })
    );
    assert!(nul.encode(47).is_ok());
    assert_eq!(p2dx().encode(0), Err(ConfigPacketError::NoSuchField(0)));
    assert_eq!(
        p2dx().encode(FIELD_COUNT + 1),
        Err(ConfigPacketError::NoSuchField(FIELD_COUNT + 1))
    );
}

#[test]
fn decode_rejects_other_types_and_survives_truncation() {
    let sip = Packet::new(0x32, &amrisim_bytes()[4..122]).unwrap();
    assert_eq!(
        ConfigPacket::decode(&sip),
        Err(ConfigPacketError::WrongType(0x32))
    );
    // Empty data: everything absent.
    let empty = ConfigPacket::decode(&Packet::new(0x20, &[]).unwrap()).unwrap();
    assert_eq!(
        empty,
        ConfigPacket {
            high_temperature_shutdown: -128,
            ..ConfigPacket::default()
        }
    );
    // Cut inside the name, which starts at 8 + 5 + 4 + 1 + 10 = 28: it ends at the end of the data,
    // like ARIA's bufToStr.
    let p = Packet::new(0x20, &amrisim_bytes()[4..4 + 31]).unwrap();
    let c = ConfigPacket::decode(&p).unwrap();
    assert_eq!((c.serial_number.as_str(), c.name.as_str()), ("SIM", "AMR"));
    assert_eq!(c.pwm_max, 400);
    assert_eq!(c.sip_cycle_time, 0);
    // Every prefix of a full packet decodes; at each field boundary it re-encodes to itself.
    let full = p2dx().encode(FIELD_COUNT).unwrap();
    let data = &full.as_bytes()[4..full.as_bytes().len() - 2];
    let boundaries: Vec<(usize, usize)> = (1..=FIELD_COUNT)
        .map(|n| (p2dx().encode(n).unwrap().as_bytes().len() - 6, n))
        .collect();
    for len in 0..=data.len() {
        let c = ConfigPacket::decode(&Packet::new(0x20, &data[..len]).unwrap()).unwrap();
        if let Some(&(_, n)) = boundaries.iter().find(|(l, _)| *l == len) {
            assert_eq!(
                c.encode(n).unwrap().as_bytes()[4..4 + len],
                data[..len],
                "{n}"
            );
        }
    }
}

proptest! {
    #[test]
    fn decode_is_total(data in proptest::collection::vec(any::<u8>(), 0..=MAX_DATA), kind in any::<u8>()) {
        let p = Packet::new(kind, &data).unwrap();
        let r = ConfigPacket::decode(&p);
        prop_assert_eq!(r.is_ok(), kind == 0x20);
        if let Ok(c) = r {
            // Whatever was decoded re-encodes without panicking (it may not fit: lossy strings grow).
            let _ = c.encode(FIELD_COUNT);
        }
    }

    #[test]
    fn encode_decode_round_trip(
        name in "[^\\x00]{0,12}",
        serial in "[ -~]{0,10}",
        watchdog in any::<u16>(),
        drift in any::<i16>(),
        temp in any::<i8>(),
        flags in any::<u32>(),
        gyro_fw in any::<i16>(),
        last in 1..=FIELD_COUNT,
    ) {
        let c = ConfigPacket {
            name,
            serial_number: serial,
            watchdog,
            drift_factor: drift,
            high_temperature_shutdown: temp,
            config_flags: flags,
            gyro_fw_version: gyro_fw,
            ..p2dx()
        };
        // At most 24 + 10 + 4 × 12 = 82 string bytes: always fits (85 may).
        let f = c.encode(last).unwrap();
        let d = ConfigPacket::decode(&only_packet(f.as_bytes())).unwrap();
        // The short form re-encodes to the same bytes and is a prefix of the full one.
        prop_assert_eq!(d.encode(last).unwrap(), f);
        let full = c.encode(FIELD_COUNT).unwrap();
        let n = f.as_bytes().len() - 2;
        prop_assert_eq!(&full.as_bytes()[4..n], &f.as_bytes()[4..n]);
        if last == FIELD_COUNT {
            prop_assert_eq!(d, c);
        }
    }
}
