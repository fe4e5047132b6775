//! Command-line vocabulary shared by the binary's subcommands (clap stays out of the layers).

use crate::storage::Durability;

/// How hard a commit works to survive crashes, as `--durability` names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DurabilityArg {
    /// A told result survives the server being killed (SQLite `synchronous = NORMAL`).
    Process,
    /// It also survives a power loss (`synchronous = FULL`, an fsync per commit).
    Power,
}

impl From<DurabilityArg> for Durability {
    fn from(d: DurabilityArg) -> Self {
        match d {
            DurabilityArg::Process => Durability::Process,
            DurabilityArg::Power => Durability::Power,
        }
    }
}
