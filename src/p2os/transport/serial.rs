//! The serial-port transport: raw 8N1 at a configurable baud, no flow control.

use std::io::{ErrorKind, Read, Write};
use std::time::Duration;

use super::{Transport, TransportError, hung_up, timed_out};

/// A serial port, raw 8N1 with no flow control.
pub struct SerialTransport {
    path: Option<String>,
    baud: u32,
    endpoint: String,
    write_timeout: Duration,
    port: Option<Box<dyn serialport::SerialPort>>,
}

impl std::fmt::Debug for SerialTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialTransport")
            .field("endpoint", &self.endpoint)
            .field("open", &self.port.is_some())
            .finish()
    }
}

impl SerialTransport {
    /// Opens `path` at `baud`, raw 8N1, no flow control. Writes wait at most `write_timeout`.
    pub fn open(
        path: &str,
        baud: u32,
        write_timeout: Duration,
    ) -> Result<SerialTransport, TransportError> {
        let mut t = SerialTransport::unopened(path, baud, write_timeout);
        t.reopen()?;
        Ok(t)
    }

    /// A transport for `path` that is not open yet: a [`super::super::link::Link`] over it opens it with
    /// backoff (e.g. a USB adapter not plugged in yet).
    pub fn unopened(path: &str, baud: u32, write_timeout: Duration) -> SerialTransport {
        SerialTransport {
            path: Some(path.to_string()),
            baud,
            endpoint: format!("serial:{path}@{baud}"),
            write_timeout,
            port: None,
        }
    }

    /// Wraps an already-open port (e.g. one end of `serialport::TTYPort::pair()`). It can be reopened
    /// only if the port has a name.
    pub fn from_port(
        port: Box<dyn serialport::SerialPort>,
        write_timeout: Duration,
    ) -> SerialTransport {
        let path = port.name();
        let baud = port.baud_rate().unwrap_or(0);
        SerialTransport {
            endpoint: format!("serial:{}@{baud}", path.as_deref().unwrap_or("<unnamed>")),
            path,
            baud,
            write_timeout,
            port: Some(port),
        }
    }

    fn err(&self, action: &'static str, source: serialport::Error) -> TransportError {
        TransportError::Serial {
            endpoint: self.endpoint.clone(),
            action,
            source,
        }
    }

    fn io(&self, action: &'static str, source: std::io::Error) -> TransportError {
        TransportError::io(&self.endpoint, action, source)
    }

    fn closed(&self) -> TransportError {
        TransportError::closed(&self.endpoint)
    }
}

impl Transport for SerialTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        let Some(port) = self.port.as_mut() else {
            return Err(self.closed());
        };
        if let Err(e) = port.set_timeout(timeout) {
            return Err(self.err("set timeout", e));
        }
        match port.read(buf) {
            Ok(0) if !buf.is_empty() => {
                self.port = None;
                Err(self.closed())
            }
            Ok(n) => Ok(n),
            Err(e) if timed_out(&e) => Ok(0),
            Err(e) if hung_up(&e) || e.kind() == ErrorKind::Other => {
                // POLLHUP (peer gone, USB adapter unplugged) or EIO.
                self.port = None;
                Err(self.closed())
            }
            Err(e) => Err(self.io("read", e)),
        }
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let Some(port) = self.port.as_mut() else {
            return Err(self.closed());
        };
        if let Err(e) = port.set_timeout(self.write_timeout.max(Duration::from_millis(1))) {
            return Err(self.err("set timeout", e));
        }
        match port.write_all(bytes) {
            Ok(()) => Ok(()),
            Err(e) if hung_up(&e) => {
                self.port = None;
                Err(self.closed())
            }
            Err(e) => Err(self.io("write", e)),
        }
    }

    fn reopen(&mut self) -> Result<(), TransportError> {
        self.close();
        let Some(path) = self.path.clone() else {
            return Err(TransportError::Reopen {
                endpoint: self.endpoint.clone(),
                reason: "the port has no path",
            });
        };
        let port = serialport::new(path, self.baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(self.write_timeout)
            .open()
            .map_err(|e| self.err("open", e))?;
        let _ = port.clear(serialport::ClearBuffer::All);
        self.port = Some(port);
        Ok(())
    }

    fn close(&mut self) {
        self.port = None;
    }

    fn describe(&self) -> &str {
        &self.endpoint
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pty_pair_carries_bytes_and_reports_the_hang_up() {
        let (master, slave) = serialport::TTYPort::pair().unwrap();
        let mut m = SerialTransport::from_port(Box::new(master), Duration::from_millis(100));
        let mut s = SerialTransport::from_port(Box::new(slave), Duration::from_millis(100));
        assert!(s.describe().starts_with("serial:/dev/"));
        let mut buf = [0u8; 16];
        assert_eq!(s.read(&mut buf, Duration::ZERO).unwrap(), 0);
        m.write_all(&[0xFA, 0xFB, 3, 0, 0, 0]).unwrap();
        let mut n = 0;
        for _ in 0..100 {
            n += s.read(&mut buf[n..], Duration::from_millis(10)).unwrap();
            if n == 6 {
                break;
            }
        }
        assert_eq!(&buf[..n], &[0xFA, 0xFB, 3, 0, 0, 0]);
        s.write_all(&[1, 2]).unwrap();
        let mut n = 0;
        for _ in 0..100 {
            n += m.read(&mut buf[n..], Duration::from_millis(10)).unwrap();
            if n == 2 {
                break;
            }
        }
        assert_eq!(&buf[..n], &[1, 2]);
        m.close();
        let mut closed = false;
        for _ in 0..100 {
            match s.read(&mut buf, Duration::from_millis(10)) {
                Err(TransportError::Closed { .. }) => {
                    closed = true;
                    break;
                }
                Ok(_) => {}
                Err(e) => panic!("{e}"),
            }
        }
        assert!(closed, "the slave never saw the master close");
    }
}
