//! Reading labelled class folders: `DIR/{Left,Straight,Right[,Blocked]}/`, each holding samples
//! as `NNNN.left.png`, `NNNN.right.png`, `NNNN.floor.png`, `NNNN.disp.pfm` (the layout of
//! `navcam sim dataset`), or plain `*.png` / `*.jpg` images (the thesis's and
//! `navcam dataset export`'s layout). The parts of a sample share their stem (`NNNN`).

use super::EvalError;
use crate::nav::Label;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One labelled sample and the files it consists of.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Sample {
    /// The stem shared by the sample's files.
    pub id: String,
    pub label: Label,
    /// Left camera image (`*.left.png` / `*.left.jpg`).
    pub left: Option<PathBuf>,
    /// Right camera image.
    pub right: Option<PathBuf>,
    /// Ground-truth floor mask (`*.floor.png`, 255 floor / 0 other).
    pub floor: Option<PathBuf>,
    /// Ground-truth disparity (`*.disp.pfm`).
    pub disp: Option<PathBuf>,
    /// A plain image (neither of the above): a photo or a mask, depending on the data set.
    pub image: Option<PathBuf>,
}

impl Sample {
    /// A sample with no files yet.
    pub fn new(id: &str, label: Label) -> Sample {
        Sample {
            id: id.to_owned(),
            label,
            left: None,
            right: None,
            floor: None,
            disp: None,
            image: None,
        }
    }

    /// The camera image a monocular pipeline reads: `*.left.*`, else the plain image.
    pub fn left_image(&self) -> Option<&PathBuf> {
        self.left.as_ref().or(self.image.as_ref())
    }

    /// The floor mask `mask-gt` reads: `*.floor.png`, else the plain image (checked to be a
    /// mask when it is read, [`is_mask`]).
    pub fn mask_image(&self) -> Option<&PathBuf> {
        self.floor.as_ref().or(self.image.as_ref())
    }
}

/// Whether a grey image looks like a binary floor mask: at least 95 % of its pixels are black
/// or white (within 16 grey levels; JPEG and resampling blur the edges).
pub fn is_mask(img: &crate::image::Gray) -> bool {
    let n = img.data().len();
    let binary = img
        .data()
        .iter()
        .filter(|&&v| !(16..=239).contains(&v))
        .count();
    n > 0 && binary * 100 >= n * 95
}

/// Which part of a sample a file name is, and its stem.
fn classify_name(name: &str) -> Option<(&str, &'static str)> {
    const PARTS: [(&str, &str); 9] = [
        (".left.png", "left"),
        (".left.jpg", "left"),
        (".right.png", "right"),
        (".right.jpg", "right"),
        (".floor.png", "floor"),
        // `navcam segment`'s masks, and the usual names of masks beside their photographs.
        (".mask.png", "floor"),
        ("_mask.png", "floor"),
        ("-mask.png", "floor"),
        (".disp.pfm", "disp"),
    ];
    let lower = name.to_ascii_lowercase();
    for (suffix, part) in PARTS {
        if lower.ends_with(suffix) {
            let stem = &name[..name.len() - suffix.len()];
            // `navcam segment` names the mask of `X.left.png` `X.left.mask.png`.
            let stem = match stem.len().checked_sub(5) {
                Some(i) if part == "floor" && stem[i..].eq_ignore_ascii_case(".left") => &stem[..i],
                _ => stem,
            };
            return Some((stem, part));
        }
    }
    for ext in [".png", ".jpg", ".jpeg"] {
        if lower.ends_with(ext) {
            return Some((&name[..name.len() - ext.len()], "image"));
        }
    }
    None
}

/// `dir`'s class folders, named as the labels in any case (`Left`, `left`, `LEFT`), in label
/// order, then by path.
fn class_folders(dir: &Path) -> std::io::Result<Vec<(Label, PathBuf)>> {
    let mut folders: Vec<(Label, PathBuf)> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .filter_map(|p| {
            let label = p.file_name()?.to_str()?.parse::<Label>().ok()?;
            Some((label, p))
        })
        .collect();
    folders.sort_by(|a, b| (a.0.index(), &a.1).cmp(&(b.0.index(), &b.1)));
    Ok(folders)
}

/// All samples under `dir`'s class folders, ordered by class then id.
pub fn read_class_folders(dir: &Path) -> Result<Vec<Sample>, EvalError> {
    let io = |source| EvalError::Io {
        dir: dir.to_owned(),
        source,
    };
    if !dir.is_dir() {
        return Err(EvalError::NoClassFolders {
            dir: dir.to_owned(),
            hint: " (not a directory)".to_owned(),
        });
    }
    let folders = class_folders(dir).map_err(io)?;
    if folders.is_empty() {
        // A tree split into train / test / validation folders: name them, since merging the
        // splits would score a model on its own training data.
        let mut splits: Vec<String> = std::fs::read_dir(dir)
            .map_err(io)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| class_folders(p).is_ok_and(|f| !f.is_empty()))
            .filter_map(|p| Some(p.file_name()?.to_string_lossy().into_owned()))
            .collect();
        splits.sort();
        let hint = match splits.as_slice() {
            [] => String::new(),
            _ => format!(
                "; its subfolders {} hold class folders: give one of them as --data",
                splits.join(", ")
            ),
        };
        return Err(EvalError::NoClassFolders {
            dir: dir.to_owned(),
            hint,
        });
    }
    let mut samples = Vec::new();
    for (label, folder) in folders {
        let mut by_id: BTreeMap<String, Sample> = BTreeMap::new();
        for entry in std::fs::read_dir(&folder).map_err(io)? {
            let path = entry.map_err(io)?.path();
            let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
                continue;
            };
            let Some((stem, part)) = classify_name(name) else {
                continue;
            };
            let s = by_id
                .entry(stem.to_owned())
                .or_insert_with(|| Sample::new(stem, label));
            let slot = match part {
                "left" => &mut s.left,
                "right" => &mut s.right,
                "floor" => &mut s.floor,
                "disp" => &mut s.disp,
                _ => &mut s.image,
            };
            if let Some(other) = slot.replace(path.clone()) {
                // Which of the two is meant cannot be told by name: say so rather than pick.
                let (a, b) = if other < path {
                    (&other, &path)
                } else {
                    (&path, &other)
                };
                let what = match part {
                    "left" => "left image",
                    "right" => "right image",
                    "floor" => "floor mask",
                    "disp" => "disparity",
                    _ => "plain image",
                };
                return Err(EvalError::Sample {
                    id: stem.to_owned(),
                    reason: format!(
                        "{} and {} are both its {what}; name a photograph's floor mask \
                         {stem}.floor.png (or {stem}.mask.png, {stem}_mask.png)",
                        a.display(),
                        b.display()
                    ),
                });
            }
        }
        samples.extend(by_id.into_values());
    }
    if samples.is_empty() {
        return Err(EvalError::NoSamples {
            dir: dir.to_owned(),
        });
    }
    Ok(samples)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_parts_by_stem() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir(d.path().join("Left")).unwrap();
        std::fs::create_dir(d.path().join("Blocked")).unwrap();
        for f in [
            "Left/0001.left.png",
            "Left/0001.right.png",
            "Left/0001.floor.png",
            "Left/0001.disp.pfm",
            "Left/0002.floor.png",
            "Left/notes.txt",
            "Blocked/photo.JPG",
        ] {
            std::fs::write(d.path().join(f), b"").unwrap();
        }
        let s = read_class_folders(d.path()).unwrap();
        assert_eq!(s.len(), 3);
        assert_eq!(s[0].id, "0001");
        assert_eq!(s[0].label, Label::Left);
        assert!(s[0].left.is_some() && s[0].right.is_some() && s[0].disp.is_some());
        assert!(s[0].floor.as_ref().unwrap().ends_with("0001.floor.png"));
        assert!(s[1].left.is_none() && s[1].floor.is_some());
        assert_eq!(s[2].label, Label::Blocked);
        assert!(s[2].image.is_some() && s[2].floor.is_none());
    }

    #[test]
    fn class_folders_match_in_any_case() {
        let d = tempfile::tempdir().unwrap();
        for f in [
            "left/a.floor.png",
            "STRAIGHT/b.floor.png",
            "Forward/c.floor.png",
        ] {
            let p = d.path().join(f);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, b"").unwrap();
        }
        let s = read_class_folders(d.path()).unwrap();
        let got: Vec<(&str, Label)> = s.iter().map(|s| (s.id.as_str(), s.label)).collect();
        assert_eq!(got, [("a", Label::Left), ("b", Label::Straight)]);
    }

    #[test]
    fn masks_beside_photographs_pair_by_their_usual_names() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir(d.path().join("Right")).unwrap();
        for f in [
            "Right/a.jpg",
            "Right/a_mask.png",
            "Right/b.png",
            "Right/b-MASK.png",
            "Right/c.left.png",
            "Right/c.left.mask.png",
            "Right/d.jpg",
            "Right/d.mask.png",
        ] {
            std::fs::write(d.path().join(f), b"").unwrap();
        }
        let s = read_class_folders(d.path()).unwrap();
        let ids: Vec<&str> = s.iter().map(|s| s.id.as_str()).collect();
        assert_eq!(ids, ["a", "b", "c", "d"]);
        for s in &s {
            assert!(s.floor.is_some() && s.left_image().is_some(), "{s:?}");
            assert_ne!(s.floor.as_ref(), s.left_image());
        }
        // A photograph and a mask under one name with nothing to tell them apart: an error
        // naming both, not a silent pick.
        std::fs::write(d.path().join("Right/e.jpg"), b"").unwrap();
        std::fs::write(d.path().join("Right/e.png"), b"").unwrap();
        let err = read_class_folders(d.path()).unwrap_err().to_string();
        assert!(
            err.contains("e.jpg") && err.contains("e.png") && err.contains("e.floor.png"),
            "{err}"
        );
    }

    #[test]
    fn empty_or_missing_folders_are_errors() {
        let d = tempfile::tempdir().unwrap();
        assert!(matches!(
            read_class_folders(d.path()),
            Err(EvalError::NoClassFolders { .. })
        ));
        std::fs::create_dir(d.path().join("Right")).unwrap();
        assert!(matches!(
            read_class_folders(d.path()),
            Err(EvalError::NoSamples { .. })
        ));
        // Split trees: the error names the splits that hold class folders.
        let d = tempfile::tempdir().unwrap();
        for split in ["validation/Left", "train/right", "notes"] {
            std::fs::create_dir_all(d.path().join(split)).unwrap();
        }
        let err = read_class_folders(d.path()).unwrap_err().to_string();
        assert!(
            err.ends_with(
                "its subfolders train, validation hold class folders: give one of them as --data"
            ),
            "{err}"
        );
        let err = read_class_folders(&d.path().join("notes/missing")).unwrap_err();
        assert!(err.to_string().contains("not a directory"), "{err}");
    }
}
