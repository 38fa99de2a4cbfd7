//! Outputs that are never left half-written: a tool writes under a hidden name beside the
//! output and moves the file into place only once it is whole, so a failure (a damaged
//! input found halfway, a full disk) leaves any old output as it was and nothing else behind.
//! An output that is the input, by inode (a hard link, a symlink, another spelling of the
//! path), is refused before anything is written.

use anyhow::{bail, Context, Result};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// A file being written at [`Pending::path`], to become the output on [`Pending::commit`];
/// dropped uncommitted (an error on the way), the partial file is removed.
#[derive(Debug)]
pub struct Pending {
    partial: PathBuf,
    output: PathBuf,
    committed: bool,
}

impl Pending {
    /// Writes `output` through `.NAME.partial` beside it.
    pub fn new(output: &Path) -> Self {
        Self::at(super::pipeline::partial_path(output), output)
    }

    /// As [`Pending::new`], keeping the extension last (`.NAME.partial.png`), for writers that
    /// choose the format by the extension.
    pub fn keeping_extension(output: &Path) -> Self {
        let stem = output
            .file_stem()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let name = match output.extension() {
            Some(ext) => format!(".{stem}.partial.{}", ext.to_string_lossy()),
            None => format!(".{stem}.partial"),
        };
        Self::at(output.with_file_name(name), output)
    }

    fn at(partial: PathBuf, output: &Path) -> Self {
        // A stale partial file of an earlier, killed run is replaced.
        let _ = std::fs::remove_file(&partial);
        Self {
            partial,
            output: output.to_owned(),
            committed: false,
        }
    }

    /// Where to write.
    pub fn path(&self) -> &Path {
        &self.partial
    }

    /// Moves the whole file to the output (replacing an older one).
    pub fn commit(mut self) -> Result<()> {
        // The old output is removed first: renaming over an existing file makes ext4 write
        // the new one out at once (its `auto_da_alloc` safeguard); a rename to a free name does
        // not (see `pipeline::commit`).
        match std::fs::remove_file(&self.output) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e).with_context(|| format!("cannot replace {}", self.output.display()))
            }
            _ => {}
        }
        std::fs::rename(&self.partial, &self.output).with_context(|| {
            format!(
                "cannot move {} to {}",
                self.partial.display(),
                self.output.display()
            )
        })?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

/// Whether `a` and `b` name one file (same device and inode: hard links, symlinks and other
/// spellings of a path included). False when either does not exist.
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

/// Refuses an output that is the input (by inode, so a hard link to it too), or one of the
/// parts of a split input: a typo must never destroy a recording.
pub fn refuse_overwriting_input(input: &Path, output: &Path) -> Result<()> {
    let mut inputs = vec![input.to_owned()];
    inputs.extend(recording::split::existing_parts(input));
    for i in &inputs {
        if same_file(i, output) {
            let how = match std::fs::metadata(output) {
                Ok(m) if m.nlink() > 1 => " (a hard link to it)",
                _ => "",
            };
            bail!(
                "the output {} is the input {}{how}: choose another file name",
                output.display(),
                i.display()
            );
        }
    }
    Ok(())
}
