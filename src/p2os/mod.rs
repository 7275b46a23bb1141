//! The Pioneer P2OS robot link: packet codec, SIP decoding, the connection state machine, transports,
//! a robot emulator and the capture decoder behind `agvd decode`.
//!
//! Everything protocol-related is sans-IO: [`packet`], [`command`], [`sip`], [`link`] and [`emulator`]
//! take bytes and a `now: Time` and return bytes and events. Only [`transport`] and the emulator's TCP
//! server touch the operating system; [`dump`] writes to any `io::Write`.

pub mod command;
pub mod dump;
pub mod emulator;
pub mod link;
pub mod packet;
pub mod robot;
pub mod sip;
pub mod transport;

pub use command::Command;

pub use packet::{DecodeStats, Frame, Packet, StreamDecoder};
pub use robot::RobotParams;
