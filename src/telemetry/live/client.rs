//! One viewer's connection: the WebSocket handshake (the client must offer `foxglove.websocket.v1`),
//! `serverInfo` and `advertise`, then the viewer's subscriptions in and its messages out, until it
//! leaves or the server stops. Its own thread: a slow viewer stalls nothing but itself.

use std::collections::HashMap;
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::Ordering;
use std::time::Duration;

use tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tungstenite::http::HeaderValue;
use tungstenite::{Error as WsError, Message, WebSocket};

use super::protocol::{self, ClientOp, SUBPROTOCOL};
use super::{CLIENT_QUEUE, POLL, ServerShared, Viewer};

/// How long a write to a viewer may block before the viewer is dropped.
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);

fn offers_subprotocol(req: &Request) -> bool {
    req.headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .any(|v| v.split(',').any(|p| p.trim() == SUBPROTOCOL))
}

/// Serves the viewer on `stream` until it leaves or the server stops.
pub(super) fn serve(stream: TcpStream, peer: SocketAddr, id: u64, shared: &ServerShared) {
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_nodelay(true);
    let _ = stream.set_read_timeout(Some(WRITE_TIMEOUT));
    let _ = stream.set_write_timeout(Some(WRITE_TIMEOUT));
    let callback = |req: &Request, mut resp: Response| -> Result<Response, ErrorResponse> {
        if !offers_subprotocol(req) {
            let mut e = ErrorResponse::new(Some(format!("agvd speaks only {SUBPROTOCOL}")));
            *e.status_mut() = tungstenite::http::StatusCode::BAD_REQUEST;
            return Err(e);
        }
        resp.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            HeaderValue::from_static(SUBPROTOCOL),
        );
        Ok(resp)
    };
    let mut ws = match tungstenite::accept_hdr(stream, callback) {
        Ok(ws) => ws,
        Err(e) => {
            tracing::debug!(%peer, error = %e, "live view: handshake failed");
            return;
        }
    };
    let _ = ws.get_ref().set_read_timeout(Some(POLL));
    let (tx, rx) = crossbeam_channel::bounded(CLIENT_QUEUE);
    let hello = [
        protocol::server_info(&format!("agvd-{}", std::process::id())),
        protocol::advertise(),
    ];
    if hello
        .into_iter()
        .try_for_each(|m| ws.send(Message::text(m)))
        .is_err()
    {
        return;
    }
    shared
        .viewers
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push(Viewer {
            id,
            subscriptions: HashMap::new(),
            tx,
        });
    tracing::info!(%peer, "live view: a viewer connected");
    let why = run(&mut ws, &rx, id, shared);
    shared
        .viewers
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .retain(|v| v.id != id);
    let _ = ws.close(None);
    let _ = ws.flush();
    tracing::info!(%peer, reason = why, "live view: a viewer left");
}

fn run(
    ws: &mut WebSocket<TcpStream>,
    rx: &crossbeam_channel::Receiver<Vec<u8>>,
    id: u64,
    shared: &ServerShared,
) -> &'static str {
    loop {
        if shared.stop.load(Ordering::Relaxed) {
            return "the server stopped";
        }
        let mut wrote = false;
        while let Ok(frame) = rx.try_recv() {
            if ws.write(Message::binary(frame)).is_err() {
                return "write failed";
            }
            shared.sent.fetch_add(1, Ordering::Relaxed);
            wrote = true;
        }
        if wrote && ws.flush().is_err() {
            return "write failed";
        }
        match ws.read() {
            Ok(Message::Text(text)) => {
                if let Some(reply) = handle(text.as_str(), id, shared)
                    && ws.send(Message::text(reply)).is_err()
                {
                    return "write failed";
                }
            }
            Ok(Message::Close(_)) => return "closed by the viewer",
            Ok(_) => {}
            Err(WsError::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(WsError::ConnectionClosed | WsError::AlreadyClosed) => {
                return "closed by the viewer";
            }
            Err(_) => return "connection lost",
        }
    }
}

/// Applies a client's message to its subscriptions; returns a status to send back, if any.
fn handle(text: &str, id: u64, shared: &ServerShared) -> Option<String> {
    let op = match protocol::parse_client(text) {
        Ok(op) => op,
        Err(e) => return Some(protocol::status(2, &e.to_string())),
    };
    let mut viewers = shared.viewers.lock().unwrap_or_else(|e| e.into_inner());
    let v = viewers.iter_mut().find(|v| v.id == id)?;
    match op {
        ClientOp::Subscribe(subs) => {
            let known = |c: u32| {
                crate::telemetry::recording::Topic::ALL
                    .iter()
                    .any(|&t| super::channel_id(t) == c)
            };
            let mut unknown = Vec::new();
            for (sub, channel) in subs {
                if known(channel) {
                    v.subscriptions.insert(channel, sub);
                } else {
                    unknown.push(channel);
                }
            }
            (!unknown.is_empty()).then(|| protocol::status(1, &format!("no channel {unknown:?}")))
        }
        ClientOp::Unsubscribe(ids) => {
            v.subscriptions.retain(|_, sub| !ids.contains(sub));
            None
        }
        ClientOp::Other(op) => Some(protocol::status(1, &format!("`{op}` is not supported"))),
    }
}
