//! The shipped methods as checked values ([`crate::method::Method`]): each
//! module turns its experiment-file settings into the method, and says how
//! the method trains, what it saves and what it deploys.
//!
//! A new method is one more module here and one variant in a front end's
//! experiment schema.

/// Serialises a checked method as the settings it was checked from, so a
/// saved experiment reads as the file that was given.
macro_rules! serialize_as_config {
    ($method:ty) => {
        impl serde::Serialize for $method {
            fn serialize<Z: serde::Serializer>(&self, serializer: Z) -> std::result::Result<Z::Ok, Z::Error> {
                crate::method::Method::config(self).serialize(serializer)
            }
        }
    };
}

pub mod ccac;
pub mod mfpd;
pub mod shield;
pub mod smpc;

/// The sigmoid sharpness `ccrl-cli check` smooths the cost with for methods
/// that have none of their own (the paper's CCAC value).
pub const CHECK_ETA: f64 = 10.0;

/// The trained network a method that trains deploys.
fn trained(actor: Option<ccrl_core::policy::Actor>) -> crate::Result<ccrl_core::policy::Actor> {
    actor.ok_or_else(|| crate::Error::missing("policy", "a trained policy is needed"))
}
