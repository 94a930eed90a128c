//! The results database: every finished or aborted race in one SQLite file
//! (`runs/pitwall.sqlite` by default), so that variants can be compared across races.
//!
//! ```text
//! let mut db = Db::open(Path::new("runs/pitwall.sqlite"))?;
//! db.record(&race::read_run(dir)?, None)?;        // one transaction per race
//! let board = db.leaderboard(&Filter::default(), RankBy::BestLap)?;
//! let runs = db.runs(&Filter::default(), 20)?;
//! ```
//!
//! Decisions:
//! - rusqlite with the bundled SQLite (no system library). WAL journal, so that readers never
//!   block the writer and a process killed mid-write leaves the last committed state;
//!   `synchronous = NORMAL` (durable at every checkpoint, safe against corruption in WAL);
//!   a 10 s busy timeout and `BEGIN IMMEDIATE` writes, so that several `pitwall race`es
//!   finishing at once queue up instead of failing.
//! - A race is recorded from its run folder, after it ends, in one transaction: a run folder
//!   recorded again (by `pitwall report DIR`, say) replaces its rows, keyed by the folder's
//!   absolute path. Nothing is written while a race runs, so a race killed mid-way cannot
//!   leave the database half-written: its folder is recorded as aborted, with the laps and
//!   incidents its logs hold ([`crate::race::read_run`] rebuilds them), when `pitwall report
//!   DIR` reads it or when the next `pitwall race` beside it finds it unrecorded
//!   ([`Db::unrecorded`]).
//! - The schema has a version table and migrations (`schema`); a database newer than this
//!   pitwall is refused, not touched.
//! - A variant is an entry's profile name together with the hash of its resolved tuning
//!   (controller, tuning and vehicle model; name and description left out): the same name with
//!   other numbers is another variant, and the leaderboard shows the hash. A sweep (issue 5,
//!   later) records its races with a `sweep` label and gives each variant its own profile name.

mod query;
mod record;
mod schema;

use std::path::{Path, PathBuf};
use std::time::Duration;

use rusqlite::Connection;

pub use query::{Filter, RankBy, RunRow, VariantRow};
pub use record::is_running;

/// Where the database goes when `--db` is not given.
pub const DEFAULT_DB: &str = "runs/pitwall.sqlite";

/// The schema version this pitwall writes.
pub const SCHEMA_VERSION: i64 = schema::MIGRATIONS.len() as i64;

/// How long a writer waits for another one before it gives up.
const BUSY_TIMEOUT: Duration = Duration::from_secs(10);

/// Why the database could not be opened, read or written. One line, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum DbError {
    #[error("{}: cannot {what}: {error}", path.display())]
    Sql { path: PathBuf, what: &'static str, error: rusqlite::Error },
    #[error("{}: cannot create its folder: {error}", path.display())]
    Folder { path: PathBuf, error: std::io::Error },
    #[error(
        "{}: schema version {found} is newer than this pitwall's ({SCHEMA_VERSION}): use a newer \
         pitwall, or another --db",
        path.display()
    )]
    NewerSchema { path: PathBuf, found: i64 },
}

/// An open results database.
pub struct Db {
    conn: Connection,
    path: PathBuf,
}

impl Db {
    /// Opens (or creates, with its folder) the database at `path`, in WAL mode, migrated to
    /// [`SCHEMA_VERSION`].
    pub fn open(path: &Path) -> Result<Db, DbError> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)
                .map_err(|error| DbError::Folder { path: parent.to_owned(), error })?;
        }
        let sql = |what| sql_err(path, what);
        let conn = Connection::open(path).map_err(sql("open the database"))?;
        conn.busy_timeout(BUSY_TIMEOUT).map_err(sql("set the busy timeout"))?;
        let mode: String = conn
            .query_row("PRAGMA journal_mode = WAL", [], |r| r.get(0))
            .map_err(sql("switch to WAL"))?;
        debug_assert_eq!(mode.to_ascii_lowercase(), "wal");
        conn.execute_batch("PRAGMA synchronous = NORMAL; PRAGMA foreign_keys = ON;")
            .map_err(sql("set its pragmas"))?;
        let mut db = Db { conn, path: path.to_owned() };
        db.migrate()?;
        Ok(db)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The journal mode in force (`wal`).
    pub fn journal_mode(&self) -> Result<String, DbError> {
        self.conn
            .query_row("PRAGMA journal_mode", [], |r| r.get(0))
            .map_err(self.err("read the journal mode"))
    }

    pub fn schema_version(&self) -> Result<i64, DbError> {
        version(&self.conn).map_err(self.err("read the schema version"))
    }

    fn err(&self, what: &'static str) -> impl FnOnce(rusqlite::Error) -> DbError {
        sql_err(&self.path, what)
    }

    /// Applies the migrations above the file's version, in one immediate transaction (a second
    /// process opening a new file at the same time waits, then finds it migrated).
    fn migrate(&mut self) -> Result<(), DbError> {
        let path = self.path.clone();
        let sql = |what| sql_err(&path, what);
        let tx = self
            .conn
            .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
            .map_err(sql("start the schema migration"))?;
        tx.execute_batch("CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL)")
            .map_err(sql("create the version table"))?;
        let found = version(&tx).map_err(sql("read the schema version"))?;
        if found > SCHEMA_VERSION {
            return Err(DbError::NewerSchema { path: self.path.clone(), found });
        }
        for (i, step) in schema::MIGRATIONS.iter().enumerate().skip(found as usize) {
            tx.execute_batch(step).map_err(sql("migrate the schema"))?;
            tx.execute("DELETE FROM schema_version", []).map_err(sql("set the schema version"))?;
            tx.execute("INSERT INTO schema_version (version) VALUES (?1)", [i as i64 + 1])
                .map_err(sql("set the schema version"))?;
        }
        tx.commit().map_err(sql("commit the schema migration"))
    }
}

/// The error of `what` failing on the database at `path`.
fn sql_err(path: &Path, what: &'static str) -> impl FnOnce(rusqlite::Error) -> DbError {
    let path = path.to_owned();
    move |error| DbError::Sql { path, what, error }
}

fn version(conn: &Connection) -> rusqlite::Result<i64> {
    conn.query_row("SELECT COALESCE(MAX(version), 0) FROM schema_version", [], |r| r.get(0))
}

/// The absolute path a run folder is keyed by (symlinks resolved where the folder exists).
pub fn run_dir_key(dir: &Path) -> String {
    let abs = std::fs::canonicalize(dir)
        .or_else(|_| std::path::absolute(dir))
        .unwrap_or_else(|_| dir.to_owned());
    abs.to_string_lossy().into_owned()
}
