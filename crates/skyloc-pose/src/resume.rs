//! Resuming a localisation run (`skyloc localize`): every finished frame is
//! appended to a
//! checkpoint beside the output, `<out>.partial.jsonl`, and a run with the
//! same key (the settings, models, map index and frame list) skips the
//! frames it holds. The final pose file and report are written atomically
//! at the end, then the checkpoint is removed, so an interrupted run leaves
//! no half-written output, and a resumed run writes the same poses and
//! evaluation as an uninterrupted one (the timings in the report are those
//! of the run that localised each frame).
//!
//! Format: the first line is `{"skyloc_localize_checkpoint": 1, "key":
//! "<hex>"}`, then one line per frame, `{"index": i, "name": ...,
//! "frame_key": "<hex of the frame's image and depth bytes>", "line":
//! <pose-file line or null>, "entry": <the report's frame entry>}`. A torn
//! last line (the run was killed mid-write) is dropped.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use crate::{Error, Result};

/// Format version of the checkpoint.
const CHECKPOINT_VERSION: u64 = 1;
/// Header field naming the format.
const HEADER_FIELD: &str = "skyloc_localize_checkpoint";

/// One finished frame.
#[derive(Debug, Clone)]
pub struct Done {
    /// Digest of the frame's inputs (image and depth bytes): a resumed run
    /// reuses the frame only when they are unchanged.
    pub frame_key: String,
    /// The frame's line of the pose file (none when not localised).
    pub line: Option<String>,
    /// The frame's entry of the report's `frames_detail`.
    pub entry: Value,
}

/// An open checkpoint.
#[derive(Debug)]
pub struct Checkpoint {
    path: PathBuf,
    file: std::fs::File,
    /// Finished frames by index.
    pub done: Vec<Option<Done>>,
}

/// What [`Checkpoint::open`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Resumed {
    /// Frames the checkpoint already holds (each is reused only when its
    /// `frame_key` still matches).
    pub frames: usize,
    /// A checkpoint of other settings, inputs or models was there and is
    /// replaced (the run starts over).
    pub replaced_other: bool,
}

/// The checkpoint path of the output `out`.
pub fn path_of(out: &Path) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".partial.jsonl");
    out.with_file_name(name)
}

/// The frames a checkpoint holds for `key`, or `None` when it is absent,
/// of another key or unreadable. A line that does not parse ends the read
/// (a torn last write).
fn read(path: &Path, key: &str, names: &[String]) -> Option<Vec<Option<Done>>> {
    let text = skyloc_core::fsutil::read_regular_to_string(path).ok()?;
    let mut lines = text.lines();
    let header: Value = serde_json::from_str(lines.next()?).ok()?;
    if header[HEADER_FIELD].as_u64() != Some(CHECKPOINT_VERSION)
        || header["key"].as_str() != Some(key)
    {
        return None;
    }
    let mut done = vec![None; names.len()];
    for l in lines {
        let Ok(v) = serde_json::from_str::<Value>(l) else {
            break;
        };
        let (Some(i), Some(name)) = (v["index"].as_u64(), v["name"].as_str()) else {
            break;
        };
        let i = i as usize;
        if names.get(i).map(String::as_str) != Some(name) {
            break;
        }
        done[i] = Some(Done {
            frame_key: v["frame_key"].as_str().unwrap_or_default().to_owned(),
            line: v["line"].as_str().map(str::to_owned),
            entry: v["entry"].clone(),
        });
    }
    Some(done)
}

impl Checkpoint {
    /// Opens the checkpoint of `out` for `key` and the frames `names`:
    /// resumes a matching one (rewritten without a torn tail), else starts
    /// a new one.
    pub fn open(out: &Path, key: &str, names: &[String]) -> Result<(Self, Resumed)> {
        let path = path_of(out);
        let (done, replaced_other) = match read(&path, key, names) {
            Some(d) => (d, false),
            None => (vec![None; names.len()], path.exists()),
        };
        let mut text = json!({HEADER_FIELD: CHECKPOINT_VERSION, "key": key}).to_string();
        text.push('\n');
        for (i, d) in done.iter().enumerate() {
            if let (Some(d), Some(name)) = (d, names.get(i)) {
                text.push_str(&record(i, name, d).to_string());
                text.push('\n');
            }
        }
        skyloc_core::fsutil::write_bytes_atomic(&path, text.as_bytes())?;
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        let frames = done.iter().filter(|d| d.is_some()).count();
        Ok((
            Self { path, file, done },
            Resumed {
                frames,
                replaced_other,
            },
        ))
    }

    /// Appends a finished frame.
    pub fn push(&mut self, index: usize, name: &str, done: Done) -> Result<()> {
        let mut line = record(index, name, &done).to_string();
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .and_then(|()| self.file.flush())
            .map_err(|e| Error::io(&self.path, e))?;
        if let Some(slot) = self.done.get_mut(index) {
            *slot = Some(done);
        }
        Ok(())
    }

    /// Removes the checkpoint (the outputs are written).
    pub fn finish(self) -> Result<()> {
        drop(self.file);
        std::fs::remove_file(&self.path).map_err(|e| Error::io(&self.path, e))
    }
}

/// A checkpoint line. `Value`'s `Display` is `serde_json::to_string`, which
/// cannot fail on a `Value`.
fn record(index: usize, name: &str, d: &Done) -> Value {
    json!({"index": index, "name": name, "frame_key": d.frame_key, "line": d.line, "entry": d.entry})
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names() -> Vec<String> {
        ["a", "b", "c"].map(String::from).to_vec()
    }

    fn done(i: usize) -> Done {
        Done {
            frame_key: format!("k{i}"),
            line: Some(format!("f{i} 1 0 0 0 0 0 0")),
            entry: json!({"name": format!("f{i}"), "confidence": 0.1 * i as f64}),
        }
    }

    #[test]
    fn resumes_the_same_key_drops_a_torn_line_and_restarts_on_another_key() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("poses.txt");
        let (mut c, resumed) = Checkpoint::open(&out, "k1", &names()).unwrap();
        assert_eq!(resumed.frames, 0);
        assert!(!resumed.replaced_other);
        c.push(0, "a", done(0)).unwrap();
        c.push(2, "c", done(2)).unwrap();
        drop(c);
        // A torn write after the two frames.
        let p = path_of(&out);
        let mut f = std::fs::OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"{\"index\": 1, \"na").unwrap();
        drop(f);
        let (c, resumed) = Checkpoint::open(&out, "k1", &names()).unwrap();
        assert_eq!(resumed.frames, 2);
        assert!(c.done[1].is_none());
        assert_eq!(c.done[2].as_ref().unwrap().entry, done(2).entry);
        assert_eq!(c.done[0].as_ref().unwrap().line, done(0).line);
        assert_eq!(c.done[0].as_ref().unwrap().frame_key, "k0");
        drop(c);
        // The torn tail is gone from the file.
        let text = std::fs::read_to_string(&p).unwrap();
        assert_eq!(text.lines().count(), 3, "{text}");
        // Another key, or another frame list, starts over.
        let (c, resumed) = Checkpoint::open(&out, "k2", &names()).unwrap();
        assert_eq!(resumed.frames, 0);
        assert!(resumed.replaced_other);
        drop(c);
        let (c, _) = Checkpoint::open(&out, "k2", &names()).unwrap();
        let mut c = c;
        c.push(1, "b", done(1)).unwrap();
        drop(c);
        let other: Vec<String> = ["a", "x", "c"].map(String::from).to_vec();
        let (c, resumed) = Checkpoint::open(&out, "k2", &other).unwrap();
        assert_eq!(resumed.frames, 0);
        c.finish().unwrap();
        assert!(!p.exists());
    }
}
