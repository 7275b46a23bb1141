//! The Foxglove WebSocket protocol v1 (`foxglove.websocket.v1`) as far as the live view speaks it:
//! the server's `serverInfo`, `advertise` and `status` JSON messages, the client's `subscribe` and
//! `unsubscribe`, and the binary Message Data frame (opcode 0x01, subscription id u32 LE, timestamp
//! u64 LE nanoseconds, payload).

use base64::Engine as _;
use serde_json::{Value, json};

use super::channel_id;
use crate::telemetry::recording::{Topic, schema};

/// The WebSocket subprotocol.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// The Message Data opcode.
pub const MESSAGE_DATA: u8 = 0x01;

/// The `serverInfo` message (no optional capabilities).
pub fn server_info(session: &str) -> String {
    json!({
        "op": "serverInfo",
        "name": format!("agvd {}", env!("CARGO_PKG_VERSION")),
        "capabilities": [],
        "metadata": {},
        "sessionId": session,
    })
    .to_string()
}

/// The `advertise` message for every channel: protobuf, each schema a base64 `FileDescriptorSet`.
pub fn advertise() -> String {
    let b64 = base64::engine::general_purpose::STANDARD;
    let channels: Vec<Value> = Topic::ALL
        .iter()
        .map(|&t| {
            let s = t.schema();
            json!({
                "id": channel_id(t),
                "topic": t.name(),
                "encoding": schema::ENCODING,
                "schemaName": s.name,
                "schema": b64.encode(&s.data),
                "schemaEncoding": schema::ENCODING,
            })
        })
        .collect();
    json!({ "op": "advertise", "channels": channels }).to_string()
}

/// A `status` message: `level` 0 info, 1 warning, 2 error.
pub fn status(level: u8, message: &str) -> String {
    json!({ "op": "status", "level": level, "message": message }).to_string()
}

/// A Message Data frame.
pub fn message_data(subscription: u32, timestamp_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(13 + payload.len());
    out.push(MESSAGE_DATA);
    out.extend_from_slice(&subscription.to_le_bytes());
    out.extend_from_slice(&timestamp_ns.to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// What a client asked for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ClientOp {
    /// Subscribe: (subscription id, channel id) pairs.
    Subscribe(Vec<(u32, u32)>),
    /// Unsubscribe these subscription ids.
    Unsubscribe(Vec<u32>),
    /// Anything else (ignored), with its `op`.
    Other(String),
}

/// Why a client's text message was refused (the reason is sent back to it as a status).
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The message is not JSON.
    #[error("not JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The message has no string `op`.
    #[error("no `op`")]
    NoOp,
    /// The operation lacks its list.
    #[error("`{op}` without `{field}`")]
    Missing {
        /// The operation.
        op: &'static str,
        /// The field it needs.
        field: &'static str,
    },
    /// A field of `subscribe` is not a u32.
    #[error("`subscribe`: `{0}` is not a u32")]
    NotU32(&'static str),
    /// A subscription id of `unsubscribe` is not a u32.
    #[error("`unsubscribe`: an id is not a u32")]
    IdNotU32,
}

/// Parses a client's JSON text message.
pub fn parse_client(text: &str) -> Result<ClientOp, ClientError> {
    let v: Value = serde_json::from_str(text)?;
    let op = v
        .get("op")
        .and_then(Value::as_str)
        .ok_or(ClientError::NoOp)?;
    let num = |v: &Value, k: &'static str| -> Result<u32, ClientError> {
        v.get(k)
            .and_then(Value::as_u64)
            .and_then(|n| u32::try_from(n).ok())
            .ok_or(ClientError::NotU32(k))
    };
    match op {
        "subscribe" => v
            .get("subscriptions")
            .and_then(Value::as_array)
            .ok_or(ClientError::Missing {
                op: "subscribe",
                field: "subscriptions",
            })?
            .iter()
            .map(|s| Ok((num(s, "id")?, num(s, "channelId")?)))
            .collect::<Result<_, ClientError>>()
            .map(ClientOp::Subscribe),
        "unsubscribe" => v
            .get("subscriptionIds")
            .and_then(Value::as_array)
            .ok_or(ClientError::Missing {
                op: "unsubscribe",
                field: "subscriptionIds",
            })?
            .iter()
            .map(|n| {
                n.as_u64()
                    .and_then(|n| u32::try_from(n).ok())
                    .ok_or(ClientError::IdNotU32)
            })
            .collect::<Result<_, ClientError>>()
            .map(ClientOp::Unsubscribe),
        other => Ok(ClientOp::Other(other.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn client_ops_parse_and_bad_ones_are_errors() {
        assert_eq!(
            parse_client(r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":3}]}"#).ok(),
            Some(ClientOp::Subscribe(vec![(0, 3)]))
        );
        assert_eq!(
            parse_client(r#"{"op":"unsubscribe","subscriptionIds":[0,7]}"#).ok(),
            Some(ClientOp::Unsubscribe(vec![0, 7]))
        );
        assert_eq!(
            parse_client(r#"{"op":"subscribe","subscriptions":[{"id":-1}]}"#)
                .unwrap_err()
                .to_string(),
            "`subscribe`: `id` is not a u32"
        );
        assert!(parse_client("{").is_err());
        assert!(parse_client(r#"{"op":"subscribe","subscriptions":[{"id":-1}]}"#).is_err());
        let d = message_data(5, 258, b"xy");
        assert_eq!(d[0], 1);
        assert_eq!(&d[1..5], &5u32.to_le_bytes());
        assert_eq!(&d[5..13], &258u64.to_le_bytes());
        assert_eq!(&d[13..], b"xy");
    }
}
