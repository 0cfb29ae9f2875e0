//! The crate's error type.

/// Errors of the highway crate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum HighwayError {
    /// A configuration field is out of its domain.
    #[error("{name} = {} is invalid: {why}", mdp_core::shown(*value))]
    Config {
        /// Field name (or the derived quantity that is wrong).
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is expected.
        why: &'static str,
    },
    /// A simulator state has no discrete state (another configuration, or a bug).
    #[error("cannot encode the simulator state: {0}")]
    Encode(String),
    /// A discrete state given to the simulator ([`crate::Highway::at`]) is not one of
    /// this configuration's.
    #[error("not a discrete state of this configuration: {0}")]
    State(String),
    /// The MDP could not be built (a bug if the configuration validated).
    #[error(transparent)]
    Mdp(#[from] mdp_core::MdpError),
    /// A picture or an animation could not be written.
    #[error("writing an image: {0}")]
    Image(String),
}

/// `Result` with [`HighwayError`].
pub type Result<T, E = HighwayError> = std::result::Result<T, E>;
