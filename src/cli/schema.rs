//! `pitwall schema`: the JSON Schemas of the wire messages, written to a folder (the checked-in
//! copies are `docs/schema/`).

use std::fs;
use std::path::PathBuf;

use anyhow::{Context, Result};

use pitwall::proto::schema;

/// The flags of `pitwall schema`.
#[derive(clap::Args)]
pub struct SchemaArgs {
    /// The folder to write `<message>.schema.json` into (made if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

/// `pitwall schema`: one file per message, one line per file written.
pub fn run(args: SchemaArgs) -> Result<()> {
    fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    for file in schema::all() {
        let path = args.out.join(file.file_name());
        fs::write(&path, file.text()).with_context(|| format!("writing {}", path.display()))?;
        say!("{}", path.display());
    }
    Ok(())
}
