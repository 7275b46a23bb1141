//! Encoding one input as its channel's protobuf message (a camera frame as PNG), shared by the
//! recording and the live view.

use prost::Message as _;

use super::super::schema::{CompressedImage, RobotBytes, Timestamp, TruthMsg};
use super::Payload;
use crate::clock::Time;
use crate::vision::{GrayImage, VisionError};

/// Why a message could not be encoded (it is then not recorded, and counted).
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// The protobuf encoder refused it.
    #[error("{0}")]
    Protobuf(#[from] prost::EncodeError),
    /// The frame could not be handed to OpenCV.
    #[error("{0}")]
    Frame(#[source] VisionError),
    /// OpenCV declined to encode the frame as PNG.
    #[error("OpenCV could not encode the frame as PNG")]
    PngRefused,
    /// OpenCV failed encoding the frame as PNG.
    #[error("encoding the frame as PNG: {0}")]
    Png(#[source] opencv::Error),
}

/// Encodes `payload` as its channel's protobuf message (a frame as PNG).
pub(crate) fn encode(
    payload: &Payload,
    publish_time: Time,
    out: &mut Vec<u8>,
) -> Result<(), EncodeError> {
    let full = EncodeError::Protobuf;
    match payload {
        Payload::Robot(bytes) => RobotBytes {
            data: bytes.clone(),
        }
        .encode(out)
        .map_err(full),
        Payload::Frame(image) => CompressedImage {
            timestamp: Some(Timestamp::from_nanos(publish_time.as_nanos())),
            frame_id: "camera".to_string(),
            data: png(image)?,
            format: "png".to_string(),
        }
        .encode(out)
        .map_err(full),
        Payload::Truth(t) => TruthMsg {
            lateral_m: t.lateral_m,
            heading_rad: t.heading_rad,
            along_m: t.along_m,
        }
        .encode(out)
        .map_err(full),
        Payload::Telemetry(row) => {
            row.encode_protobuf(out);
            Ok(())
        }
        Payload::Encoded(bytes) => {
            out.extend_from_slice(bytes);
            Ok(())
        }
    }
}

/// The frame as a PNG file's bytes.
fn png(image: &GrayImage) -> Result<Vec<u8>, EncodeError> {
    use opencv::core::Vector;
    let mat = image.as_mat().map_err(EncodeError::Frame)?;
    let mut buf = Vector::<u8>::new();
    let params = Vector::<i32>::from_slice(&[opencv::imgcodecs::IMWRITE_PNG_COMPRESSION, 6]);
    match opencv::imgcodecs::imencode(".png", &mat, &mut buf, &params) {
        Ok(true) => Ok(buf.as_slice().to_vec()),
        Ok(false) => Err(EncodeError::PngRefused),
        Err(e) => Err(EncodeError::Png(e)),
    }
}
