pub fn builtin_survey() -> anyhow::Result<crate::model::Scenario> {
    anyhow::bail!("todo")
}
