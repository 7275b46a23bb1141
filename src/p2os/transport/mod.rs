//! Byte transports to the robot behind one small trait: a serial port (raw 8N1, configurable baud), TCP
//! (`tcp://host:port` or `host:port`, as MobileSim and AMRISim serve a simulated Pioneer on 8101) and an
//! in-process mock pair for tests.
//!
//! A read waits at most its timeout and returns `Ok(0)` when nothing came: it never blocks forever. A
//! closed connection is [`TransportError::Closed`]; the link then calls [`Transport::reopen`] with backoff.

mod mock;
mod serial;
mod tcp;

use std::io::ErrorKind;
use std::time::Duration;

pub use mock::{MockControl, MockTransport, mock_pair};
pub use serial::SerialTransport;
pub use tcp::{TcpTransport, parse_tcp_address};

/// Errors of a transport.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The peer closed the connection (end of stream, hang-up, or a cut mock).
    #[error("{endpoint}: connection closed")]
    Closed {
        /// The endpoint, as [`Transport::describe`] names it.
        endpoint: String,
    },
    /// An operating-system error.
    #[error("{endpoint}: {action}: {source}")]
    Io {
        /// The endpoint.
        endpoint: String,
        /// What was being done.
        action: &'static str,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// The serial port could not be opened or configured.
    #[error("{endpoint}: {action}: {source}")]
    Serial {
        /// The endpoint.
        endpoint: String,
        /// What was being done.
        action: &'static str,
        /// The error.
        #[source]
        source: serialport::Error,
    },
    /// A TCP address that does not parse or resolve.
    #[error("TCP address {address:?}: {reason}")]
    Address {
        /// The address as given.
        address: String,
        /// Why it is unusable.
        reason: String,
    },
    /// This transport cannot be reopened (a serial port opened without a path, a refusing mock).
    #[error("{endpoint}: cannot reopen: {reason}")]
    Reopen {
        /// The endpoint.
        endpoint: String,
        /// Why.
        reason: &'static str,
    },
}

impl TransportError {
    /// [`TransportError::Closed`] for `endpoint`.
    pub fn closed(endpoint: impl Into<String>) -> Self {
        TransportError::Closed {
            endpoint: endpoint.into(),
        }
    }

    /// [`TransportError::Io`]: `action` on `endpoint` failed with `source`.
    pub fn io(endpoint: &str, action: &'static str, source: std::io::Error) -> Self {
        TransportError::Io {
            endpoint: endpoint.to_string(),
            action,
            source,
        }
    }
}

/// A bidirectional byte stream to the robot.
pub trait Transport: Send {
    /// Reads available bytes into `buf`, waiting at most `timeout` for the first one (`Duration::ZERO`:
    /// do not wait). `Ok(0)`: nothing arrived in time.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError>;
    /// Writes all of `bytes` (bounded by the transport's write timeout).
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError>;
    /// Closes the current connection (if any) and opens a new one to the same endpoint.
    fn reopen(&mut self) -> Result<(), TransportError>;
    /// Closes the connection; later reads and writes fail with [`TransportError::Closed`] until
    /// [`Transport::reopen`].
    fn close(&mut self);
    /// The endpoint, for logs: `tcp://host:port`, `serial:/dev/ttyS0@9600`, `mock`.
    fn describe(&self) -> &str;
}

pub(super) fn timed_out(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
    )
}

pub(super) fn hung_up(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::BrokenPipe
            | ErrorKind::ConnectionReset
            | ErrorKind::ConnectionAborted
            | ErrorKind::UnexpectedEof
            | ErrorKind::NotConnected
    )
}
