//! The Pioneer P2OS robot link: packet codec, SIP and CONFIG packet decoding, the connection state
//! machine and what it learns of the far end ([`connect`]), transports, a robot emulator, the capture
//! decoder behind `agvd decode`, and the table of robot sub-models ([`model`]) that a SYNC2 subclass
//! selects.
//!
//! Everything protocol-related is sans-IO: [`packet`], [`command`], [`sip`], [`config_packet`], [`link`]
//! and [`emulator`] take bytes and a `now: Time` and return bytes and events. Only [`transport`] and the
//! emulator's TCP server touch the operating system; [`dump`] writes to any `io::Write`.

pub mod command;
pub mod config_packet;
pub mod connect;
pub mod dump;
pub mod emulator;
pub mod link;
pub mod model;
pub mod packet;
pub mod robot;
pub mod sip;
pub mod sonar_table;
pub mod transport;

pub use command::ClientCommand;

pub use packet::{DecodeStats, EncodedPacket, Packet, StreamDecoder};
pub use robot::{RobotConfig, RobotParams};
