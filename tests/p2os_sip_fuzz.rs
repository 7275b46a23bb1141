//! A bounded property test of the SIP decoder over arbitrary packets (the normal suite's companion of
//! the cargo-fuzz target): it never panics, accepts a SIP exactly when the data holds all standard
//! fields and the announced readings, and what it accepts re-encodes byte for byte.

use agvd::p2os::packet::{EncodedPacket, MAX_DATA, Packet};
use agvd::p2os::sip::{RobotPacket, Sip, SipError, is_sip_type};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 20_000,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x51D),
        ..ProptestConfig::default()
    })]

    #[test]
    fn sip_decoder_total_and_exact(
        kind in prop_oneof![0x30u8..=0x34, any::<u8>()],
        data in prop::collection::vec(any::<u8>(), 0..=MAX_DATA),
        count in prop::option::of(0u8..=60),
    ) {
        let mut data = data;
        // Often announce a plausible reading count, so that accepted SIPs are common.
        if let (Some(n), Some(b)) = (count, data.get_mut(18)) {
            *b = n;
        }
        let p = Packet::new(kind, &data).unwrap();
        let r = RobotPacket::decode(&p);
        if !is_sip_type(kind) {
            prop_assert!(matches!(r, Ok(RobotPacket::Skipped(_))));
            prop_assert_eq!(Sip::decode(&p), Err(SipError::NotSip(kind)));
            return Ok(());
        }
        let need = data.get(18).map(|&n| 24 + 3 * usize::from(n));
        match (r, need) {
            (Ok(RobotPacket::Sip(s)), Some(need)) => {
                prop_assert!(data.len() >= need);
                prop_assert_eq!(s.sonar.len(), usize::from(data[18]));
                let again = s.encode().unwrap();
                let orig = EncodedPacket::encode(kind, &data).unwrap();
                prop_assert_eq!(again.as_bytes(), orig.as_bytes());
            }
            (Err(SipError::TooShort { len, need: n }), need) => {
                prop_assert_eq!(len, data.len());
                prop_assert!(need.is_none_or(|need| data.len() < need && n == need) || data.len() < 24);
            }
            (other, _) => prop_assert!(false, "{:?} for {} bytes", other, data.len()),
        }
    }
}
