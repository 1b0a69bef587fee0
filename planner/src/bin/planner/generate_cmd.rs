pub fn run(_a: GenCommand) -> anyhow::Result<crate::Outcome> {
    anyhow::bail!("todo")
}
#[derive(Debug, clap::Subcommand)]
pub enum GenCommand {
    Random,
}
