//! Scenario families: the paper's random ellipse missions, and lawn-mower
//! survey missions like QGroundControl's, whose default is the built-in
//! scenario the CLI plans when given no file.

pub mod random;
pub mod survey;

pub use random::{RandomParams, random};
pub use survey::{SurveyParams, survey};

use crate::model::Scenario;
use crate::scenario::{LoadError, MissionSource, build};

/// The survey parameters the built-in scenario uses (`config/survey.toml`).
pub const BUILTIN_SURVEY_TOML: &str = include_str!("../../../config/survey.toml");

/// The built-in default scenario: `config/survey.toml`'s survey fleet.
pub fn builtin_survey() -> Result<Scenario, BuiltinError> {
    let params: SurveyParams =
        toml::from_str(BUILTIN_SURVEY_TOML).map_err(|e| BuiltinError::Params(e.to_string()))?;
    let g = survey(&params).map_err(BuiltinError::Params)?;
    build(
        &g.scenario,
        "config/survey.toml".as_ref(),
        MissionSource::Memory(&g.missions),
        "survey",
    )
    .map_err(BuiltinError::Load)
}

/// Why the built-in scenario could not be built (a defect of the build).
#[derive(Debug, thiserror::Error)]
pub enum BuiltinError {
    /// `config/survey.toml` does not hold valid survey parameters.
    #[error("config/survey.toml: {0}")]
    Params(String),
    /// The generated scenario does not validate.
    #[error(transparent)]
    Load(#[from] LoadError),
}
