//! Rebuilds when a migration is added: `sqlx::migrate!` embeds the migration folders, and
//! Cargo does not notice a new file in them by itself.
fn main() {
    println!("cargo:rerun-if-changed=migrations");
}
