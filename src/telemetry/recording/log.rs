//! agvd's log messages in the recording (`/agvd/log`, `foxglove.Log`): a `tracing` layer that, while a
//! recording is attached, hands every event the log filter lets through to it, stamped with the run's
//! clock. The recording's own writer thread is never recorded (a write failure it logs must not wait
//! for the queue it drains).

use std::fmt::Write as _;
use std::sync::RwLock;

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::{Context, Layer};

use super::foxglove::{Log, level};
use super::schema::Timestamp;
use super::writer::THREAD_NAME;
use super::{Recorder, Topic};

static SINK: RwLock<Option<Recorder>> = RwLock::new(None);

/// Records every log event into `rec` from now on (until [`detach`]).
pub fn attach(rec: Recorder) {
    *SINK.write().unwrap_or_else(|e| e.into_inner()) = Some(rec);
}

/// Stops recording log events.
pub fn detach() {
    *SINK.write().unwrap_or_else(|e| e.into_inner()) = None;
}

/// The `tracing` layer that records log events while a recording is attached.
#[derive(Debug, Default, Clone, Copy)]
pub struct LogLayer;

struct Text(String);

impl Visit for Text {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        } else {
            let _ = write!(self.0, " {}={value:?}", field.name());
        }
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        } else {
            let _ = write!(self.0, " {}={value}", field.name());
        }
    }
}

impl<S: Subscriber> Layer<S> for LogLayer {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let Some(rec) = SINK.read().ok().and_then(|g| g.clone()) else {
            return;
        };
        if std::thread::current().name() == Some(THREAD_NAME) {
            return;
        }
        let meta = event.metadata();
        let mut text = Text(String::new());
        event.record(&mut text);
        let now = rec.clock().now();
        let log = Log {
            timestamp: Some(Timestamp::from_nanos(now.as_nanos())),
            level: match *meta.level() {
                Level::ERROR => level::ERROR,
                Level::WARN => level::WARNING,
                Level::INFO => level::INFO,
                _ => level::DEBUG,
            },
            message: text.0,
            name: meta.target().to_string(),
            file: meta.file().unwrap_or_default().to_string(),
            line: meta.line().unwrap_or(0),
        };
        rec.publish(Topic::Log, now, now, &log);
    }
}
