//! Trial leases. Every trial ask hands out is held for its study's `lease_seconds`; a heartbeat
//! extends the lease by as much again. A trial whose lease runs out before its tell expires:
//! it leaves the model's fantasies and the budget at once (the ask path expires leases before
//! it reads the study), and its point may be handed out again. A late tell on an expired trial
//! is accepted: the observation is real (the arm did grasp there), and refusing it would turn a
//! slow network into lost data, which is what optuna's users complain of most (#4234). If a
//! later trial took the point meanwhile, the model simply has two observations there.
//!
//! Lease times come from the database's clock (SQLite's `now`: the server machine's clock,
//! UTC), so a lease survives a server restart.

/// The default lease: ten minutes. A robot grasp takes seconds to minutes, so a client that
/// never heartbeats keeps a trial through the longest ordinary grasp, and a robot that died is
/// noticed within ten minutes; a client that heartbeats (every third of the lease, as the
/// bundled clients do) keeps a trial as long as it runs.
pub const DEFAULT_LEASE_SECONDS: u32 = 600;

/// The longest lease: a week (a trial longer than that without a heartbeat is a dead client).
pub const MAX_LEASE_SECONDS: u32 = 7 * 24 * 3600;

/// How often the bundled clients heartbeat: a third of the lease, so that two heartbeats may
/// be lost before a live trial expires.
pub fn heartbeat_interval(lease_seconds: u32) -> std::time::Duration {
    std::time::Duration::from_secs_f64(f64::from(lease_seconds.max(1)) / 3.0)
}
