//! Typed messages over Zenoh: the pure [`Outbox`] and [`Inbox`] of `handguide-cores`
//! (stamp and encode; decode, freshness, sequence, counted refusals) behind a Zenoh
//! publisher and the subscriber loop of each node.

use handguide_protocol::NodeName;
use handguide_protocol::codec;
use handguide_protocol::msg::Message;

pub use handguide_cores::inbox::{
    Counters, FreshnessWindow, Inbox, Outbox, Rejection, decode_counted,
};

/// Why a message was not sent.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    /// The message failed validation or was too large: a bug in the sender.
    #[error(transparent)]
    Encode(#[from] codec::EncodeError),
    /// Zenoh refused the put.
    #[error("zenoh put failed: {0}")]
    Zenoh(String),
}

/// A publisher of messages of type `M` on one key: each `put` stamps the next header
/// (source, sequence, the node's time), encodes and sends.
pub struct Publisher<M> {
    inner: zenoh::pubsub::Publisher<'static>,
    outbox: Outbox<M>,
}

impl<M: Message> std::fmt::Debug for Publisher<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher")
            .field("key", &self.inner.key_expr().as_str())
            .field("kind", &M::KIND)
            .finish()
    }
}

impl<M: Message> Publisher<M> {
    /// Declares a publisher on `key` for node `source`.
    pub async fn declare(
        session: &zenoh::Session,
        key: String,
        source: NodeName,
    ) -> Result<Self, zenoh::Error> {
        let inner = session.declare_publisher(key).await?;
        Ok(Publisher {
            inner,
            outbox: Outbox::new(source),
        })
    }

    /// Stamps `msg` with the next header at `now_ns`, encodes it and puts it. On error the
    /// caller counts `tx.dropped` (`names::TX_DROPPED`).
    pub async fn put(&mut self, msg: M, now_ns: u64) -> Result<(), PublishError> {
        let bytes = self.outbox.seal(msg, now_ns)?;
        self.inner
            .put(bytes)
            .await
            .map_err(|e| PublishError::Zenoh(e.to_string()))
    }
}
