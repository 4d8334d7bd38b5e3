//! The open set of plants experiment files can name.
//!
//! A plant type is registered under a name (`CarFollowing`, or a user's
//! `Room`); the experiment file's `system: Room((...))` then reads the
//! plant's own parameter type and builds it. The shipped plants are
//! registered the same way as a user's. The built plant sits behind
//! [`PlantCommands`], whose methods run the monomorphic pipeline for its
//! type: dispatch happens once per command, never per step.

use crate::pipeline::{Built, PlantCommands};
use ccrl_core::Plant;
use serde::de::{self, DeserializeSeed, Deserializer, EnumAccess, VariantAccess, Visitor};
use serde::{Deserialize, Serialize, Serializer};
use std::any::Any;
use std::fmt;
use std::marker::PhantomData;
use std::sync::{Arc, OnceLock};

/// Plant types by name.
#[derive(Clone, Default)]
pub struct PlantRegistry {
    entries: Vec<Arc<dyn PlantEntry>>,
}

impl fmt::Debug for PlantRegistry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.names()).finish()
    }
}

/// Why a registration was refused.
#[derive(Debug, thiserror::Error)]
pub enum RegistryError {
    /// Two plants under one name.
    #[error("plant name {0:?} is registered twice")]
    Duplicate(String),
    /// A name an experiment file could not write.
    #[error("plant name {0:?} must be an identifier (letters, digits, _; not starting with a digit)")]
    BadName(String),
}

impl PlantRegistry {
    /// A registry without plants.
    pub fn empty() -> Self {
        Self::default()
    }

    /// The plants shipped in `ccrl-systems`.
    pub fn shipped() -> Self {
        use ccrl_systems::{CarFollowing, CarFollowingDrag, LinearGaussian, Pendulum, TwoTanks};
        let mut r = Self::empty();
        let names = [
            r.register::<CarFollowing>("CarFollowing"),
            r.register::<CarFollowingDrag>("CarFollowingDrag"),
            r.register::<Pendulum>("Pendulum"),
            r.register::<LinearGaussian>("LinearGaussian"),
            r.register::<TwoTanks>("TwoTanks"),
        ];
        debug_assert!(names.iter().all(Result::is_ok), "shipped plant names are distinct identifiers");
        r
    }

    /// Registers plant type `P` under `name`, which experiment files then
    /// write as `system: name((...))`.
    pub fn register<P: Plant>(&mut self, name: &'static str) -> Result<(), RegistryError> {
        let ident = name.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !ident {
            return Err(RegistryError::BadName(name.into()));
        }
        if self.find(name).is_some() {
            return Err(RegistryError::Duplicate(name.into()));
        }
        self.entries.push(Arc::new(Entry::<P>(name, PhantomData)));
        Ok(())
    }

    /// The registered names, in registration order.
    pub fn names(&self) -> Vec<&'static str> {
        self.entries.iter().map(|e| e.name()).collect()
    }

    fn find(&self, name: &str) -> Option<&Arc<dyn PlantEntry>> {
        self.entries.iter().find(|e| e.name() == name)
    }
}

static INSTALLED: OnceLock<PlantRegistry> = OnceLock::new();

/// Makes `registry` the one experiment files are read with, for the rest of
/// the process. Fails if a registry was installed or used already.
pub fn install(registry: PlantRegistry) -> Result<(), PlantRegistry> {
    INSTALLED.set(registry)
}

/// The registry experiment files are read with: the installed one, or the
/// shipped plants if none was installed.
pub fn installed() -> &'static PlantRegistry {
    INSTALLED.get_or_init(PlantRegistry::shipped)
}

/// One registered plant type: reads its parameters from a file.
trait PlantEntry: Send + Sync {
    fn name(&self) -> &'static str;
    fn parse<'de>(&self, d: &mut dyn erased_serde::Deserializer<'de>) -> Result<PlantSpec, erased_serde::Error>;
}

struct Entry<P>(&'static str, PhantomData<fn() -> P>);

impl<P: Plant> PlantEntry for Entry<P> {
    fn name(&self) -> &'static str {
        self.0
    }

    fn parse<'de>(&self, d: &mut dyn erased_serde::Deserializer<'de>) -> Result<PlantSpec, erased_serde::Error> {
        let params: P::Params = erased_serde::deserialize(d)?;
        Ok(PlantSpec::new::<P>(self.0, params))
    }
}

/// A plant as an experiment file names it: the registered name and the
/// plant's parameters. The plant is built once, on first use.
#[derive(Clone)]
pub struct PlantSpec {
    inner: Arc<dyn SpecOf>,
}

impl PlantSpec {
    /// The spec of plant type `P` under `name` with `params`.
    pub fn new<P: Plant>(name: &'static str, params: P::Params) -> Self {
        Self { inner: Arc::new(Spec::<P> { name, params, built: OnceLock::new() }) }
    }

    /// The registered name.
    pub fn name(&self) -> &'static str {
        self.inner.name()
    }

    /// The built plant and the commands that run on it; built (and its
    /// parameters checked) on the first call, shared afterwards.
    pub fn commands(&self) -> ccrl_core::Result<&dyn PlantCommands> {
        self.inner.commands()
    }
}

trait SpecOf: Send + Sync {
    fn name(&self) -> &'static str;
    fn params(&self) -> &dyn erased_serde::Serialize;
    fn params_debug(&self) -> &dyn fmt::Debug;
    fn as_any(&self) -> &dyn Any;
    fn same(&self, other: &dyn SpecOf) -> bool;
    fn commands(&self) -> ccrl_core::Result<&dyn PlantCommands>;
}

struct Spec<P: Plant> {
    name: &'static str,
    params: P::Params,
    built: OnceLock<Built<P>>,
}

impl<P: Plant> SpecOf for Spec<P> {
    fn name(&self) -> &'static str {
        self.name
    }
    fn params(&self) -> &dyn erased_serde::Serialize {
        &self.params
    }
    fn params_debug(&self) -> &dyn fmt::Debug {
        &self.params
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn same(&self, other: &dyn SpecOf) -> bool {
        other.as_any().downcast_ref::<Self>().is_some_and(|o| o.name == self.name && o.params == self.params)
    }
    fn commands(&self) -> ccrl_core::Result<&dyn PlantCommands> {
        if let Some(b) = self.built.get() {
            return Ok(b);
        }
        let plant = P::from_params(&self.params)?;
        Ok(self.built.get_or_init(|| Built::new(plant)))
    }
}

impl fmt::Debug for PlantSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}({:?})", self.name(), self.inner.params_debug())
    }
}

impl PartialEq for PlantSpec {
    fn eq(&self, other: &Self) -> bool {
        self.inner.same(other.inner.as_ref())
    }
}

impl Serialize for PlantSpec {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_newtype_variant("PlantSpec", 0, self.name(), self.inner.params())
    }
}

impl<'de> Deserialize<'de> for PlantSpec {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_enum("PlantSpec", &[], SpecVisitor(installed()))
    }
}

struct SpecVisitor(&'static PlantRegistry);

impl<'de> Visitor<'de> for SpecVisitor {
    type Value = PlantSpec;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "a plant, one of {}", self.0.names().join(", "))
    }

    fn visit_enum<A: EnumAccess<'de>>(self, data: A) -> Result<PlantSpec, A::Error> {
        let (Identifier(name), variant) = data.variant()?;
        let Some(entry) = self.0.find(&name) else {
            return Err(de::Error::custom(format!(
                "unknown plant `{name}`; registered plants: {}",
                self.0.names().join(", ")
            )));
        };
        variant.newtype_variant_seed(ParamsSeed(entry.as_ref()))
    }
}

/// A variant name: formats write it bare, so it is read as an identifier.
struct Identifier(String);

impl<'de> Deserialize<'de> for Identifier {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Name;
        impl Visitor<'_> for Name {
            type Value = Identifier;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a plant name")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Identifier, E> {
                Ok(Identifier(v.to_string()))
            }
        }
        deserializer.deserialize_identifier(Name)
    }
}

struct ParamsSeed<'a>(&'a dyn PlantEntry);

impl<'de> DeserializeSeed<'de> for ParamsSeed<'_> {
    type Value = PlantSpec;

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<PlantSpec, D::Error> {
        let mut erased = <dyn erased_serde::Deserializer>::erase(deserializer);
        self.0.parse(&mut erased).map_err(de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ccrl_systems::CarFollowing;

    #[test]
    fn names_are_checked() {
        let mut r = PlantRegistry::shipped();
        assert!(matches!(r.register::<CarFollowing>("CarFollowing"), Err(RegistryError::Duplicate(_))));
        assert!(matches!(r.register::<CarFollowing>("Car Following"), Err(RegistryError::BadName(_))));
        assert!(matches!(r.register::<CarFollowing>("9car"), Err(RegistryError::BadName(_))));
        r.register::<CarFollowing>("Car2").unwrap();
        assert_eq!(r.names().len(), 6);
    }

    #[test]
    fn a_spec_round_trips_through_ron_and_compares_by_value() {
        let spec: PlantSpec = ron::from_str("CarFollowing((min_gap: 3.0))").unwrap();
        assert_eq!(spec.name(), "CarFollowing");
        let text = ron::to_string(&spec).unwrap();
        assert!(text.starts_with("CarFollowing(") && text.contains("min_gap:3.0"), "{text}");
        let again: PlantSpec = ron::from_str(&text).unwrap();
        assert_eq!(spec, again);
        let other: PlantSpec = ron::from_str("CarFollowing(())").unwrap();
        assert_ne!(spec, other);
        assert_eq!(spec.commands().unwrap().state_dim(), 3);
    }

    #[test]
    fn unknown_names_list_the_registered_plants() {
        let err = ron::from_str::<PlantSpec>("Room(())").unwrap_err().to_string();
        assert!(err.contains("unknown plant `Room`") && err.contains("CarFollowing, CarFollowingDrag"), "{err}");
        let err = ron::from_str::<PlantSpec>("CarFollowing((min_gapp: 1.0))").unwrap_err().to_string();
        assert!(err.contains("min_gapp"), "{err}");
    }
}
