//! Scenario families: the paper's random ellipse missions, and lawn-mower
//! survey missions like QGroundControl's (in the model crate, since the
//! simulator and the bridge's tests fly the built-in one too), whose
//! default is the built-in scenario the CLI plans when given no file.

pub mod random;

pub use droneport_model::survey::{
    self, BUILTIN_SURVEY_TOML, BuiltinError, SurveyParams, builtin_survey, survey,
};
pub use random::{RandomParams, random};
