//! The client's error type.

use fleetsim_proto::{ErrorCode, ProtoError};

/// Everything that can go wrong talking to fleetsim.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// A server answered with an error (its stable code is in [`ProtoError::code`]).
    #[error("server error {}", .0)]
    Server(#[source] ProtoError),
    /// No server answered in time.
    #[error("no fleetsim server answered {key} (is one running, are the Zenoh endpoints right, and does the router's access control let this key through? a query waits up to {timeout_s} s)")]
    NoReply { key: String, timeout_s: f64 },
    /// A message could not be decoded.
    #[error("undecodable message on {key}: {error}")]
    Decode {
        key: String,
        #[source]
        error: ProtoError,
    },
    /// Invalid input given to the client (an id that is not a key chunk, ...).
    #[error("{0}")]
    Invalid(ProtoError),
    /// The Zenoh layer failed (the cause is kept as its source).
    #[error("zenoh: {0}")]
    Zenoh(#[source] zenoh::Error),
    /// Building the Zenoh config failed.
    #[error(transparent)]
    Config(#[from] fleetsim_zenoh_args::ZenohArgsError),
    /// A go-to-pose controller could not reach its goal.
    #[error("goal not reached: {0}")]
    Unreachable(String),
}

impl ClientError {
    /// The server's error code, if the server refused the request.
    pub fn code(&self) -> Option<ErrorCode> {
        match self {
            ClientError::Server(e) | ClientError::Invalid(e) => Some(e.code),
            _ => None,
        }
    }
}

impl From<zenoh::Error> for ClientError {
    fn from(e: zenoh::Error) -> Self {
        ClientError::Zenoh(e)
    }
}
