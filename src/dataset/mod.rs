//! `navcam dataset export`: labelled pairs from recorded sessions into the class-folder tree
//! the training pipeline reads (`models/train/datasets.py`), split into training and
//! validation sets by time blocks and optionally balanced, as the thesis did.
//!
//! ```text
//! OUT/train/{Left,Straight,Right,Blocked}/NAME.left.jpg   the left image, bytes as recorded
//!                                         NAME.right.jpg  the right image beside it
//!                                         NAME.floor.png  ground-truth floor mask (simulated sessions)
//!                                         NAME.disp.pfm   ground-truth disparity, when recorded
//! OUT/val/...                             the same for the validation set
//! OUT/export.json                         options, counts and one entry per exported pair
//! ```
//!
//! `NAME` is `SESSION_SEQ` (the session directory's name and the pair's sequence number, six
//! digits). Pairs without a label (unlabelled or discarded while recording) are skipped.
//!
//! **Split.** Consecutive pairs of a recording look nearly alike, so a random split would put
//! near-duplicates on both sides and flatter the validation score. Each session's pairs are
//! cut into *time blocks* of `block_s` seconds (a pause longer than that also starts a new
//! block), and whole blocks go to one side. Blocks are grouped by their majority class and,
//! within each group, dealt in time order so that the validation share stays at `1 - split`
//! as closely as whole blocks allow (error diffusion; deterministic): every class with three
//! or more blocks gets validation blocks, spread through the recordings.
//!
//! **Balance.** With `balance`, each side keeps as many pairs of every class as its smallest
//! non-empty class has (the thesis: "we limit the number of images used per class to that of
//! the lowest class"), chosen evenly spaced in time so that the kept pairs cover the whole
//! recording. A class with no pairs at all is reported and does not zero the others.
//!
//! [`pseudo`]: stereo pseudo-labels of recorded sessions for the floor segmenter
//! (`navcam dataset pseudo-label`).

pub mod pseudo;

use crate::nav::Label;
use crate::session::{SessionError, SessionReader};
use serde::Serialize;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Settings of an export.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportOptions {
    /// Fraction of pairs for training, in (0, 1]; the rest is validation.
    pub split: f64,
    /// Balance each side to its smallest non-empty class.
    pub balance: bool,
    /// Length of a time block in seconds.
    pub block_s: f64,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            split: 0.8,
            balance: false,
            block_s: 10.0,
        }
    }
}

/// Errors of an export; each names the file or option.
#[derive(Debug, Error)]
pub enum ExportError {
    #[error("session {path}: {source}")]
    Session {
        path: PathBuf,
        #[source]
        source: SessionError,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Invalid(String),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ExportError + '_ {
    move |source| ExportError::Io {
        path: path.to_owned(),
        source,
    }
}

/// One side of the split.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Train,
    Val,
}

impl Side {
    pub fn dir(self) -> &'static str {
        match self {
            Side::Train => "train",
            Side::Val => "val",
        }
    }
}

/// A labelled pair found in a session.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub session: usize,
    /// Index in the session's frame list.
    pub index: usize,
    pub seq: u64,
    pub t_us: u64,
    pub label: Label,
    /// Global block number.
    pub block: usize,
}

/// One exported pair, as listed in `export.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Exported {
    pub name: String,
    pub split: Side,
    pub label: Label,
    pub session: String,
    pub seq: u64,
    pub block: usize,
    pub t_us: u64,
}

/// What an export did.
#[derive(Clone, Debug, Serialize)]
pub struct ExportReport {
    pub sessions: Vec<String>,
    /// Pairs written per side and class (Left, Straight, Right, Blocked).
    pub train: [u64; 4],
    pub val: [u64; 4],
    /// Labelled pairs found per class, before splitting and balancing.
    pub found: [u64; 4],
    /// Pairs skipped for having no label (unlabelled or discarded).
    pub unlabelled: u64,
    /// Labelled pairs left out by balancing.
    pub dropped_by_balance: u64,
    pub blocks_train: usize,
    pub blocks_val: usize,
    /// Problems the session reader tolerated (torn tails), per session.
    pub read_issues: Vec<String>,
    /// Classes missing from a side.
    pub warnings: Vec<String>,
    pub split: f64,
    pub balance: bool,
    pub block_s: f64,
    pub pairs: Vec<Exported>,
}

/// Cuts each session's labelled pairs into time blocks: a block spans at most `block_us`
/// from its first pair, and a gap of more than `block_us` starts a new one. `pairs` are
/// `(session, t_us)` in recording order; returns one block number per pair.
pub fn time_blocks(pairs: &[(usize, u64)], block_us: u64) -> Vec<usize> {
    let mut out = Vec::with_capacity(pairs.len());
    let mut block = 0usize;
    let mut current: Option<(usize, u64, u64)> = None; // (session, start, last)
    for &(s, t) in pairs {
        match current {
            Some((cs, start, last))
                if cs == s
                    && t >= last
                    && t.saturating_sub(start) < block_us
                    && t - last <= block_us => {}
            Some(_) => {
                block += 1;
                current = Some((s, t, t));
            }
            None => current = Some((s, t, t)),
        }
        if let Some(c) = current.as_mut() {
            c.2 = t;
        }
        out.push(block);
    }
    out
}

/// Deals blocks (given as their pair counts, in time order) to the two sides so that the
/// validation share tracks `1 - split`: a block goes to validation when that brings the
/// validation count closer to its target than leaving it out would.
pub fn assign_blocks(block_sizes: &[usize], split: f64) -> Vec<Side> {
    let target = 1.0 - split;
    let (mut val, mut total) = (0usize, 0usize);
    block_sizes
        .iter()
        .map(|&n| {
            let over = (val + n) as f64 - target * (total + n) as f64;
            let side = if over <= n as f64 / 2.0 + 1e-9 && target > 0.0 {
                val += n;
                Side::Val
            } else {
                Side::Train
            };
            total += n;
            side
        })
        .collect()
}

/// [`assign_blocks`] within each group of blocks sharing a majority class, so that the
/// validation side gets blocks of every class that has enough of them.
pub fn assign_blocks_by_class(block_sizes: &[usize], majority: &[Label], split: f64) -> Vec<Side> {
    let mut sides = vec![Side::Train; block_sizes.len()];
    for l in Label::ALL {
        let idx: Vec<usize> = (0..block_sizes.len())
            .filter(|&b| majority[b] == l)
            .collect();
        let sizes: Vec<usize> = idx.iter().map(|&b| block_sizes[b]).collect();
        for (b, side) in idx.into_iter().zip(assign_blocks(&sizes, split)) {
            sides[b] = side;
        }
    }
    sides
}

/// Indices of `keep` items out of `n`, evenly spaced (all of them when `keep >= n`).
pub fn evenly_spaced(n: usize, keep: usize) -> Vec<usize> {
    if keep >= n {
        return (0..n).collect();
    }
    (0..keep).map(|i| (2 * i + 1) * n / (2 * keep)).collect()
}

/// Keeps, per class, as many candidates as the smallest non-empty class has, evenly spaced
/// in time. `items` are indices into `cands`, in time order.
pub fn balance(cands: &[Candidate], items: &[usize]) -> Vec<usize> {
    let mut by_class: [Vec<usize>; 4] = Default::default();
    for &i in items {
        by_class[cands[i].label.index()].push(i);
    }
    let Some(min) = by_class.iter().map(Vec::len).filter(|&n| n > 0).min() else {
        return Vec::new();
    };
    let mut kept: Vec<usize> = by_class
        .iter()
        .flat_map(|c| evenly_spaced(c.len(), min).into_iter().map(|k| c[k]))
        .collect();
    kept.sort();
    kept
}

fn session_names(dirs: &[PathBuf]) -> Vec<String> {
    let base: Vec<String> = dirs
        .iter()
        .map(|d| {
            let d = std::fs::canonicalize(d).unwrap_or_else(|_| d.clone());
            d.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "session".into())
                .chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' {
                        c
                    } else {
                        '-'
                    }
                })
                .collect()
        })
        .collect();
    base.iter()
        .enumerate()
        .map(|(i, b)| {
            if base.iter().filter(|x| *x == b).count() > 1 {
                format!("{b}-{i}")
            } else {
                b.clone()
            }
        })
        .collect()
}

fn ext_of(rel: &str) -> &str {
    Path::new(rel)
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("jpg")
}

/// Exports `sessions` into `out` (which must not hold an export yet).
pub fn export(
    sessions: &[PathBuf],
    out: &Path,
    opts: &ExportOptions,
) -> Result<ExportReport, ExportError> {
    if sessions.is_empty() {
        return Err(ExportError::Invalid("no session given".into()));
    }
    if !(opts.split > 0.0 && opts.split <= 1.0) {
        return Err(ExportError::Invalid(format!(
            "--split {} is not in (0, 1]",
            opts.split
        )));
    }
    if !(opts.block_s > 0.0 && opts.block_s.is_finite()) {
        return Err(ExportError::Invalid(format!(
            "--block-s {} is not a positive number of seconds",
            opts.block_s
        )));
    }
    for side in ["train", "val"] {
        let d = out.join(side);
        if d.exists() {
            return Err(ExportError::Invalid(format!(
                "{} already exists: export into a new directory",
                d.display()
            )));
        }
    }
    let readers: Vec<SessionReader> = sessions
        .iter()
        .map(|p| {
            SessionReader::open(p).map_err(|source| ExportError::Session {
                path: p.clone(),
                source,
            })
        })
        .collect::<Result<_, _>>()?;
    let names = session_names(sessions);
    let mut read_issues = Vec::new();
    let mut unlabelled = 0u64;
    // Labelled pairs in recording order per session.
    let mut cands = Vec::new();
    for (s, r) in readers.iter().enumerate() {
        for issue in r.issues() {
            read_issues.push(format!("{}: {issue}", sessions[s].display()));
        }
        let mut order: Vec<usize> = (0..r.frames().len()).collect();
        order.sort_by_key(|&i| (r.frames()[i].t_left_us, r.frames()[i].seq));
        for i in order {
            let f = &r.frames()[i];
            match f.label {
                Some(label) => cands.push(Candidate {
                    session: s,
                    index: i,
                    seq: f.seq,
                    t_us: f.t_left_us,
                    label,
                    block: 0,
                }),
                None => unlabelled += 1,
            }
        }
    }
    let blocks = time_blocks(
        &cands
            .iter()
            .map(|c| (c.session, c.t_us))
            .collect::<Vec<_>>(),
        (opts.block_s * 1e6) as u64,
    );
    for (c, b) in cands.iter_mut().zip(&blocks) {
        c.block = *b;
    }
    let n_blocks = blocks.last().map_or(0, |b| b + 1);
    let mut sizes = vec![0usize; n_blocks];
    let mut per_class = vec![[0usize; 4]; n_blocks];
    for c in &cands {
        sizes[c.block] += 1;
        per_class[c.block][c.label.index()] += 1;
    }
    let majority: Vec<Label> = per_class
        .iter()
        .map(|n| {
            let best = (0..4)
                .max_by_key(|&i| (n[i], std::cmp::Reverse(i)))
                .unwrap_or(0);
            Label::ALL[best]
        })
        .collect();
    let sides = assign_blocks_by_class(&sizes, &majority, opts.split);
    let mut found = [0u64; 4];
    for c in &cands {
        found[c.label.index()] += 1;
    }
    let mut report = ExportReport {
        sessions: sessions.iter().map(|p| p.display().to_string()).collect(),
        train: [0; 4],
        val: [0; 4],
        found,
        unlabelled,
        dropped_by_balance: 0,
        blocks_train: sides.iter().filter(|&&s| s == Side::Train).count(),
        blocks_val: sides.iter().filter(|&&s| s == Side::Val).count(),
        read_issues,
        warnings: Vec::new(),
        split: opts.split,
        balance: opts.balance,
        block_s: opts.block_s,
        pairs: Vec::new(),
    };
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    for side in [Side::Train, Side::Val] {
        let items: Vec<usize> = (0..cands.len())
            .filter(|&i| sides[cands[i].block] == side)
            .collect();
        let kept = if opts.balance {
            let k = balance(&cands, &items);
            report.dropped_by_balance += (items.len() - k.len()) as u64;
            k
        } else {
            items
        };
        let counts = if side == Side::Train {
            &mut report.train
        } else {
            &mut report.val
        };
        for l in Label::ALL {
            let d = out.join(side.dir()).join(l.name());
            std::fs::create_dir_all(&d).map_err(io_err(&d))?;
        }
        for &i in &kept {
            let c = &cands[i];
            let r = &readers[c.session];
            let f = &r.frames()[c.index];
            let name = format!("{}_{:06}", names[c.session], c.seq);
            let dir = out.join(side.dir()).join(c.label.name());
            let copy = |rel: &str, suffix: &str| -> Result<(), ExportError> {
                let src = r.path(rel);
                let dst = dir.join(format!("{name}.{suffix}"));
                std::fs::copy(&src, &dst).map_err(io_err(&src))?;
                Ok(())
            };
            copy(&f.left, &format!("left.{}", ext_of(&f.left)))?;
            copy(&f.right, &format!("right.{}", ext_of(&f.right)))?;
            if let Some(t) = &f.truth {
                if let Some(m) = &t.floor {
                    copy(m, "floor.png")?;
                }
                if let Some(d) = &t.disparity {
                    copy(d, "disp.pfm")?;
                }
            }
            counts[c.label.index()] += 1;
            report.pairs.push(Exported {
                name,
                split: side,
                label: c.label,
                session: names[c.session].clone(),
                seq: c.seq,
                block: c.block,
                t_us: c.t_us,
            });
        }
        for l in Label::ALL {
            if counts[l.index()] == 0 && (side == Side::Train || opts.split < 1.0) {
                report
                    .warnings
                    .push(format!("{}: no {} pairs", side.dir(), l.name()));
            }
        }
    }
    let manifest = out.join("export.json");
    let text = serde_json::to_string_pretty(&report)
        .map_err(|e| ExportError::Invalid(format!("encoding the manifest: {e}")))?;
    std::fs::write(&manifest, text).map_err(io_err(&manifest))?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_cut_by_length_gap_and_session() {
        let s = 1_000_000;
        let pairs = [
            (0, 0),
            (0, 3 * s),
            (0, 9 * s),
            (0, 10 * s), // 10 s after the block's start: new block
            (0, 12 * s),
            (0, 40 * s), // a pause: new block
            (1, 41 * s), // another session: new block
            (1, 42 * s),
        ];
        assert_eq!(time_blocks(&pairs, 10 * s), vec![0, 0, 0, 1, 1, 2, 3, 3]);
        assert!(time_blocks(&[], s).is_empty());
    }

    #[test]
    fn blocks_are_dealt_to_keep_the_validation_share() {
        let sides = assign_blocks(&[10; 20], 0.8);
        let val: Vec<usize> = (0..20).filter(|&i| sides[i] == Side::Val).collect();
        assert_eq!(val, vec![2, 7, 12, 17], "every fifth block, spread in time");
        // Uneven blocks: the share stays close to 20 %.
        let sizes = [3, 17, 8, 1, 25, 6, 9, 12, 4, 30, 2, 7];
        let sides = assign_blocks(&sizes, 0.8);
        let val: usize = sizes
            .iter()
            .zip(&sides)
            .filter(|(_, s)| **s == Side::Val)
            .map(|(n, _)| n)
            .sum();
        let total: usize = sizes.iter().sum();
        assert!(
            (val as f64 / total as f64 - 0.2).abs() < 0.06,
            "{val}/{total}"
        );
        assert!(
            assign_blocks(&[5; 4], 1.0)
                .iter()
                .all(|&s| s == Side::Train)
        );
    }

    #[test]
    fn balance_keeps_the_smallest_class_count_spread_in_time() {
        assert_eq!(evenly_spaced(10, 2), vec![2, 7]);
        assert_eq!(evenly_spaced(3, 5), vec![0, 1, 2]);
        let mk = |i: usize, label| Candidate {
            session: 0,
            index: i,
            seq: i as u64,
            t_us: i as u64,
            label,
            block: 0,
        };
        let mut cands = Vec::new();
        for i in 0..12 {
            cands.push(mk(i, Label::Straight));
        }
        for i in 12..15 {
            cands.push(mk(i, Label::Left));
        }
        for i in 15..19 {
            cands.push(mk(i, Label::Right));
        }
        let items: Vec<usize> = (0..cands.len()).collect();
        let kept = balance(&cands, &items);
        let count = |l| kept.iter().filter(|&&i| cands[i].label == l).count();
        assert_eq!(count(Label::Left), 3);
        assert_eq!(count(Label::Right), 3);
        assert_eq!(
            count(Label::Straight),
            3,
            "no Blocked pairs: it does not zero the rest"
        );
        let straight: Vec<usize> = kept.iter().copied().filter(|&i| i < 12).collect();
        assert_eq!(straight, vec![2, 6, 10]);
    }
}
