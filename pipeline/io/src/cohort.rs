//! Subjects as the unit of work: which subjects a process takes (`--subjects`, `--shard`), where
//! each subject's outputs live, and the stamps that let a rerun skip what is up to date.
//!
//! A cohort run gives every subject its own output root, `<root>/subjects/subject=<id>/`, laid
//! out exactly like a whole run's (`ingest/`, `condition/`, …), so each stage's code runs on a
//! subject unchanged and two shards never write the same file. The cohort-level tables under
//! `<root>/<stage>/` are built from those roots by the merge step.
//!
//! A stage done for a subject leaves a **stamp**, `<subject root>/.stamps/<stage>.json`, written
//! last and atomically. It holds the stage's **key**: SHA-256 over the upstream stage's key, the
//! stage's resolved configuration and the emgpipe version; ingest's upstream is the subject's
//! manifest entries and its input files' content hashes. A stage is skipped when its stamp's key
//! equals the key it would have now, so a changed input or setting redoes exactly the stages that
//! depend on it. A stage that is redone first loses its stamp and its folder, so a process killed
//! at any point leaves either a complete stage with its stamp or a stage that the next run redoes
//! from scratch (removing any half-written or temporary files with the folder).
//!
//! Two processes on one output root take a lock per subject ([`SubjectLock`], an advisory
//! `flock` on `<subject root>/.lock`) and one for the merge; the second waits, then finds the
//! stamps up to date and skips.

use std::fs::File;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::manifest::Manifest;
use crate::parquet_io::{sha256_hex, write_bytes_atomic};
use crate::IoError;

/// Which subjects of a manifest a process takes: a list, a shard of the sorted ids, or both
/// (the shard of the listed ones). The same manifest and selection give the same subjects on
/// every machine, which is what lets Slurm array tasks split a cohort without talking.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SubjectSelection {
    /// Subject ids to take (all when `None`).
    pub subjects: Option<Vec<String>>,
    /// `(index, count)`: the subjects whose position in the sorted ids is `index` modulo `count`.
    /// The index counts from 0, like `SLURM_ARRAY_TASK_ID` of `--array=0-<count-1>`.
    pub shard: Option<(usize, usize)>,
}

impl SubjectSelection {
    /// Parses `i/n` (0 ≤ i < n).
    pub fn parse_shard(text: &str) -> Result<(usize, usize), String> {
        let (i, n) = text
            .split_once('/')
            .ok_or_else(|| format!("--shard {text:?}: expected index/count, e.g. 0/4"))?;
        let parse = |s: &str, what: &str| {
            s.trim()
                .parse::<usize>()
                .map_err(|_| format!("--shard {text:?}: the {what} {s:?} is not a whole number"))
        };
        let (i, n) = (parse(i, "index")?, parse(n, "count")?);
        if n == 0 || i >= n {
            return Err(format!(
                "--shard {text:?}: the index counts from 0 and must be below the count (0/{n} … {}/{n})",
                n.saturating_sub(1)
            ));
        }
        Ok((i, n))
    }

    /// The selected subject ids, sorted. An id of `subjects` that the manifest lacks is an
    /// error naming it; a shard may be empty (more shards than subjects).
    pub fn apply(&self, manifest: &Manifest) -> Result<Vec<String>, String> {
        let mut ids: Vec<String> = manifest.subjects.iter().map(|s| s.id.clone()).collect();
        ids.sort();
        ids.dedup();
        if let Some(wanted) = &self.subjects {
            for w in wanted {
                if !ids.contains(w) {
                    return Err(format!(
                        "--subjects: {w:?} is not a subject of dataset {} (its subjects: {})",
                        manifest.dataset.name,
                        ids.join(", ")
                    ));
                }
            }
            ids.retain(|id| wanted.contains(id));
        }
        if let Some((index, count)) = self.shard {
            ids = ids
                .into_iter()
                .enumerate()
                .filter(|(k, _)| k % count == index)
                .map(|(_, id)| id)
                .collect();
        }
        Ok(ids)
    }

    /// Whether anything narrows the cohort.
    pub fn is_all(&self) -> bool {
        self.subjects.is_none() && self.shard.is_none()
    }
}

impl Manifest {
    /// The manifest of one subject: its entry and its trials, every dataset-level section as is.
    pub fn only_subject(&self, id: &str) -> Manifest {
        Manifest {
            subjects: self
                .subjects
                .iter()
                .filter(|s| s.id == id)
                .cloned()
                .collect(),
            trials: self
                .trials
                .iter()
                .filter(|t| t.subject == id)
                .cloned()
                .collect(),
            ..self.clone()
        }
    }
}

/// `<root>/subjects`: the folder of the per-subject output roots.
pub fn subjects_dir(root: &Path) -> PathBuf {
    root.join("subjects")
}

/// `<root>/subjects/subject=<id>`: one subject's output root.
pub fn subject_root(root: &Path, subject_id: &str) -> PathBuf {
    subjects_dir(root).join(format!("subject={subject_id}"))
}

/// What a stage left for a subject: its key and what it rejected, so a skipped stage can still
/// list the rejections.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stamp {
    /// The stage's name (`ingest`, `condition`, …).
    pub stage: String,
    /// SHA-256 (hex) of the upstream key, the stage's configuration and the version.
    pub key: String,
    /// The emgpipe version that wrote the stamp.
    pub emgpipe_version: String,
    /// `(trial id, reason)` of each rejected trial (`*` for the whole subject).
    pub rejected: Vec<(String, String)>,
    /// Stage-specific facts a later run reports or needs (e.g. calibrate's fitted count).
    #[serde(default)]
    pub facts: serde_json::Value,
}

/// The key of a stage: SHA-256 over its upstream key, its name, its configuration (as JSON) and
/// the emgpipe version. Field order in `config` is the struct's, so the same settings give the
/// same key.
pub fn stage_key(upstream: &str, stage: &str, config: &serde_json::Value) -> String {
    let text = serde_json::json!({
        "upstream": upstream,
        "stage": stage,
        "config": config,
        "emgpipe_version": env!("CARGO_PKG_VERSION"),
    })
    .to_string();
    sha256_hex(text.as_bytes())
}

fn stamp_path(subject_root: &Path, stage: &str) -> PathBuf {
    subject_root.join(".stamps").join(format!("{stage}.json"))
}

/// The stamp a stage left, if any (an unreadable stamp counts as none: the stage is redone).
pub fn read_stamp(subject_root: &Path, stage: &str) -> Option<Stamp> {
    let text = std::fs::read_to_string(stamp_path(subject_root, stage)).ok()?;
    serde_json::from_str(&text).ok()
}

/// Writes a stage's stamp atomically; call it after every output of the stage is in place.
pub fn write_stamp(subject_root: &Path, stamp: &Stamp) -> Result<(), IoError> {
    let text = serde_json::to_string_pretty(stamp).map_err(|e| IoError::Invalid {
        path: stamp_path(subject_root, &stamp.stage).display().to_string(),
        message: e.to_string(),
    })?;
    write_bytes_atomic(&stamp_path(subject_root, &stamp.stage), text.as_bytes())
}

/// Removes a stage's stamp, then its folder (with any half-written or temporary files of a
/// killed process): the order makes a kill between the two harmless.
pub fn clear_stage(subject_root: &Path, stage: &str) -> Result<(), IoError> {
    let stamp = stamp_path(subject_root, stage);
    match std::fs::remove_file(&stamp) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(IoError::io(&stamp, e)),
    }
    let dir = subject_root.join(stage);
    match std::fs::remove_dir_all(&dir) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(IoError::io(&dir, e)),
    }
}

/// An exclusive advisory lock (`flock`) on a file, released when dropped (or when the process
/// dies, so a killed run never leaves a stale lock).
#[derive(Debug)]
pub struct SubjectLock {
    _file: File,
}

impl SubjectLock {
    /// Takes the lock on `path`, creating it; `on_wait` is called once if another process holds
    /// it, before this one blocks until it is free.
    pub fn acquire(path: &Path, on_wait: impl FnOnce()) -> Result<Self, IoError> {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| IoError::io(parent, e))?;
        }
        let file = File::options()
            .create(true)
            .truncate(false)
            .write(true)
            .open(path)
            .map_err(|e| IoError::io(path, e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                on_wait();
                file.lock().map_err(|e| IoError::io(path, e))?;
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(IoError::io(path, e)),
        }
        Ok(Self { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bundled sample's manifest with the given subject ids (trials are not needed here).
    fn manifest(ids: &[&str]) -> Manifest {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../datasets/sample/manifest.toml");
        let mut m = Manifest::from_path(&path).unwrap();
        let template = m.subjects[0].clone();
        m.trials.clear();
        m.subjects = ids
            .iter()
            .map(|id| crate::manifest::Subject {
                id: id.to_string(),
                ..template.clone()
            })
            .collect();
        m
    }

    #[test]
    fn shards_partition_the_sorted_subjects_and_a_list_narrows_them() {
        let m = manifest(&["S10", "S02", "S01", "S03", "S05"]);
        let all = SubjectSelection::default().apply(&m).unwrap();
        assert_eq!(all, ["S01", "S02", "S03", "S05", "S10"]);
        let mut union = Vec::new();
        for i in 0..3 {
            let shard = SubjectSelection {
                shard: Some((i, 3)),
                ..Default::default()
            };
            let ids = shard.apply(&m).unwrap();
            assert!(ids.len() <= 2 && !ids.is_empty(), "{ids:?}");
            union.extend(ids);
        }
        union.sort();
        assert_eq!(union, all);
        let listed = SubjectSelection {
            subjects: Some(vec!["S03".into(), "S01".into()]),
            shard: Some((1, 2)),
        };
        assert_eq!(listed.apply(&m).unwrap(), ["S03"]);
        let unknown = SubjectSelection {
            subjects: Some(vec!["S04".into()]),
            shard: None,
        };
        assert!(unknown.apply(&m).unwrap_err().contains("\"S04\""));
    }

    #[test]
    fn a_shard_is_index_over_count_from_zero() {
        assert_eq!(SubjectSelection::parse_shard("0/4"), Ok((0, 4)));
        assert_eq!(SubjectSelection::parse_shard("3/4"), Ok((3, 4)));
        for bad in ["4/4", "1/0", "a/4", "2", "-1/4"] {
            assert!(SubjectSelection::parse_shard(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn keys_change_with_upstream_config_and_stage() {
        let config = serde_json::json!({"a": 1});
        let k = stage_key("up", "condition", &config);
        assert_eq!(k, stage_key("up", "condition", &config));
        assert_ne!(k, stage_key("up2", "condition", &config));
        assert_ne!(k, stage_key("up", "calibrate", &config));
        assert_ne!(
            k,
            stage_key("up", "condition", &serde_json::json!({"a": 2}))
        );
    }

    #[test]
    fn a_cleared_stage_has_neither_stamp_nor_folder() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("subject=S01");
        std::fs::create_dir_all(root.join("condition/conditioned")).unwrap();
        std::fs::write(root.join("condition/.x.parquet.1.tmp"), b"half").unwrap();
        let stamp = Stamp {
            stage: "condition".into(),
            key: "k".into(),
            emgpipe_version: "v".into(),
            rejected: vec![("T1".into(), "bad".into())],
            facts: serde_json::Value::Null,
        };
        write_stamp(&root, &stamp).unwrap();
        assert_eq!(read_stamp(&root, "condition"), Some(stamp));
        clear_stage(&root, "condition").unwrap();
        assert_eq!(read_stamp(&root, "condition"), None);
        assert!(!root.join("condition").exists());
        clear_stage(&root, "condition").unwrap();
    }

    #[test]
    fn a_second_lock_on_the_same_file_waits() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(".lock");
        let first = SubjectLock::acquire(&path, || panic!("free")).unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        let p = path.clone();
        let waiter = std::thread::spawn(move || {
            let mut waited = false;
            let lock = SubjectLock::acquire(&p, || waited = true).unwrap();
            drop(lock);
            tx.send(waited).unwrap();
        });
        std::thread::sleep(std::time::Duration::from_millis(100));
        assert!(
            rx.try_recv().is_err(),
            "the second lock was taken while held"
        );
        drop(first);
        assert!(rx.recv().unwrap(), "the second process was told it waits");
        waiter.join().unwrap();
    }
}
