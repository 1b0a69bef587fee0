pub fn run(_a: BenchArgs) -> anyhow::Result<crate::Outcome> {
    anyhow::bail!("todo")
}
#[derive(Debug, clap::Args)]
pub struct BenchArgs {}
