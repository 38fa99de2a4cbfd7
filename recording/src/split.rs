//! Recordings split into parts by size or time: `session.mcap` becomes `session_000.mcap`,
//! `session_001.mcap`, … Each part is a complete MCAP file with the session metadata; `seq`
//! runs on across parts, and nothing is lost at a boundary (the logger switches files between
//! two drains of its queues).

use crate::reader::{
    read_recording_visit, read_recording_with, BatchSink, ReadError, ReadOptions, Recording,
};
use std::path::{Path, PathBuf};

/// The path of part `index` of a recording whose configured output is `output`.
pub fn part_path(output: &Path, index: u32) -> PathBuf {
    let stem = output
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "session".to_owned());
    let name = match output.extension() {
        Some(ext) => format!("{stem}_{index:03}.{}", ext.to_string_lossy()),
        None => format!("{stem}_{index:03}"),
    };
    output.with_file_name(name)
}

/// A file that continues the recording at `output` after a break, beside it:
/// `continuation_path("s.mcap", "restart", 1)` = `s.restart1.mcap` (a restarted logger),
/// `… "resumed", 2` = `s.resumed2.mcap` (a recording resumed after a full disk).
pub fn continuation_path(output: &Path, why: &str, n: u32) -> PathBuf {
    let stem = output
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "session".to_owned());
    let ext = output
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or_else(|| "mcap".to_owned());
    output.with_file_name(format!("{stem}.{why}{n}.{ext}"))
}

/// The first continuation of `output` for `why`, numbered `from` or above, whose name nothing
/// uses yet (neither the file nor its first part, nor any file whose name starts with it and a
/// dot, such as its own continuations): a new session's restart or resumed file never reuses an
/// earlier session's name, whatever `overwrite` says. Gives the number and the path.
pub fn free_continuation_path(output: &Path, why: &str, from: u32) -> (u32, PathBuf) {
    let taken = |path: &Path| path.exists() || part_path(path, 0).exists() || has_children(path);
    let mut n = from.max(1);
    loop {
        let path = continuation_path(output, why, n);
        if !taken(&path) || n == u32::MAX {
            return (n, path);
        }
        n += 1;
    }
}

/// Whether a file beside `path` continues it (`s.restart1.resumed1.mcap` for `s.restart1.mcap`).
fn has_children(path: &Path) -> bool {
    let (Some(dir), Some(stem)) = (path.parent(), path.file_stem()) else {
        return false;
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let prefix = format!("{}.", stem.to_string_lossy());
    std::fs::read_dir(dir).is_ok_and(|entries| {
        entries
            .flatten()
            .any(|e| e.file_name().to_string_lossy().starts_with(&prefix))
    })
}

/// The parts of a split recording that exist, in order from part 0 up to the first missing one.
pub fn existing_parts(output: &Path) -> Vec<PathBuf> {
    (0..)
        .map(|i| part_path(output, i))
        .take_while(|p| p.exists())
        .collect()
}

/// Reads a recording that may be split: `output` itself if it exists, else its parts in order,
/// joined into one [`Recording`] (samples, attitudes and health in order; metadata of the
/// first part; counts summed; complete only if every part is).
pub fn read_recording_or_parts(output: &Path) -> Result<Recording, ReadError> {
    read_recording_or_parts_with(output, ReadOptions::default())
}

/// As [`read_recording_or_parts`], decoding what `options` asks for.
pub fn read_recording_or_parts_with(
    output: &Path,
    options: ReadOptions,
) -> Result<Recording, ReadError> {
    let parts = existing_parts(output);
    if output.exists() || parts.is_empty() {
        return read_recording_with(output, options);
    }
    let mut joined: Option<Recording> = None;
    for path in &parts {
        let part = read_recording_with(path, options)?;
        match &mut joined {
            None => joined = Some(part),
            Some(all) => append(all, part),
        }
    }
    let mut all = joined.ok_or_else(|| ReadError::NotMcap {
        path: output.to_owned(),
        reason: "no part of it exists".to_owned(),
    })?;
    all.path = output.to_owned();
    Ok(all)
}

/// As [`read_recording_or_parts_with`], streamed (see [`read_recording_visit`]): the messages
/// of every part go to `sink` in order, and the returned [`Recording`] joins what describes
/// the parts. When `sink` returns `Break` no later part is read.
pub fn visit_recording_or_parts(
    output: &Path,
    options: ReadOptions,
    sink: BatchSink<'_>,
) -> Result<Recording, ReadError> {
    let parts = existing_parts(output);
    if output.exists() || parts.is_empty() {
        return read_recording_visit(output, options, sink);
    }
    let mut joined: Option<Recording> = None;
    let mut stopped = false;
    for path in &parts {
        let part = read_recording_visit(path, options, &mut |batch| {
            let flow = sink(batch);
            stopped |= flow.is_break();
            flow
        })?;
        match &mut joined {
            None => joined = Some(part),
            Some(all) => append(all, part),
        }
        if stopped {
            break;
        }
    }
    let mut all = joined.ok_or_else(|| ReadError::NotMcap {
        path: output.to_owned(),
        reason: "no part of it exists".to_owned(),
    })?;
    all.path = output.to_owned();
    Ok(all)
}

/// The metadata of a recording that may be split (of its first part; see
/// [`crate::read_metadata`]).
pub fn read_metadata_or_parts(
    output: &Path,
) -> Result<std::collections::BTreeMap<String, std::collections::BTreeMap<String, String>>, ReadError>
{
    let parts = existing_parts(output);
    match parts.first() {
        Some(first) if !output.exists() => crate::read_metadata(first),
        _ => crate::read_metadata(output),
    }
}

fn append(all: &mut Recording, part: Recording) {
    all.damage.extend(part.damage.iter().cloned());
    all.samples.extend(part.samples);
    all.attitudes.extend(part.attitudes);
    all.health.extend(part.health);
    for (name, values) in part.metadata {
        all.metadata.entry(name).or_insert(values);
    }
    for (topic, n) in part.counts {
        *all.counts.entry(topic).or_default() += n;
    }
    all.complete &= part.complete;
    all.recovered_bytes += part.recovered_bytes;
    all.total_bytes += part.total_bytes;
    all.chunks += part.chunks;
    all.damaged_chunks += part.damaged_chunks;
    all.orphan_messages += part.orphan_messages;
    if let Some(note) = part.note {
        let note = format!("{}: {note}", part.path.display());
        all.note = Some(match all.note.take() {
            Some(earlier) => format!("{earlier}; {note}"),
            None => note,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::writer::{Recorder, RecorderOptions};
    use shared::ImuSample;

    #[test]
    fn a_continuation_takes_the_first_number_no_file_uses() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("l.mcap");
        assert_eq!(free_continuation_path(&out, "restart", 1).0, 1);
        std::fs::write(dir.path().join("l.restart1.mcap"), b"x").unwrap();
        std::fs::write(dir.path().join("l.restart2_000.mcap"), b"x").unwrap();
        std::fs::write(dir.path().join("l.restart3.resumed1.mcap"), b"x").unwrap();
        let (n, path) = free_continuation_path(&out, "restart", 1);
        assert_eq!((n, path), (4, dir.path().join("l.restart4.mcap")));
        assert_eq!(free_continuation_path(&out, "restart", 7).0, 7);
    }

    #[test]
    fn parts_are_numbered_beside_the_output() {
        assert_eq!(
            part_path(Path::new("/data/flight.mcap"), 7),
            Path::new("/data/flight_007.mcap")
        );
        assert_eq!(part_path(Path::new("log"), 0), Path::new("log_000"));
    }

    #[test]
    fn parts_read_back_as_one_recording() {
        let dir = tempfile::tempdir().unwrap();
        let output = dir.path().join("s.mcap");
        for (part, seqs) in [(0, 0..3), (1, 3..5)] {
            let mut rec =
                Recorder::create(&part_path(&output, part), &RecorderOptions::default()).unwrap();
            for seq in seqs {
                rec.write_imu(
                    &ImuSample {
                        seq,
                        ..ImuSample::default()
                    },
                    seq + 1,
                )
                .unwrap();
            }
            rec.finish().unwrap();
        }
        let all = read_recording_or_parts(&output).unwrap();
        assert!(all.complete);
        let seqs: Vec<_> = all.samples.iter().map(|s| s.seq).collect();
        assert_eq!(seqs, [0, 1, 2, 3, 4]);
        assert_eq!(all.counts["/imu/sample"], 5);
    }
}
