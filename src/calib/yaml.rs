//! A reader for the subset of OpenCV's FileStorage YAML that calibration files use: top-level
//! `key: scalar`, `key: [ numbers ]` and `key: !!opencv-matrix` entries (block or flow style,
//! `data` spanning several lines), under either header OpenCV writes (`%YAML:1.0` from OpenCV
//! 3/4, which standard YAML parsers reject, or `%YAML 1.2` from OpenCV 5).
//!
//! Unknown keys and nested maps are skipped; only the fields navcam asks for are validated, and
//! every error names the file, the field and (for syntax) the line.

use super::CalibError;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A dense matrix of `f64` read from `!!opencv-matrix`.
#[derive(Clone, Debug, PartialEq)]
pub struct Matrix {
    pub rows: usize,
    pub cols: usize,
    /// Row-major values.
    pub data: Vec<f64>,
}

/// One top-level value.
#[derive(Clone, Debug, PartialEq)]
pub enum Node {
    /// A plain scalar (quotes removed).
    Scalar(String),
    /// A flow sequence of numbers (`[ 640, 480 ]`).
    Seq(Vec<f64>),
    /// An `!!opencv-matrix`.
    Matrix(Matrix),
    /// Something navcam does not read (nested map, other tag); `what` says which.
    Other(String),
}

/// The parsed top-level entries of one file, with the line each starts on.
#[derive(Clone, Debug)]
pub struct FileStorage {
    pub path: PathBuf,
    pub entries: BTreeMap<String, (usize, Node)>,
}

fn syntax(path: &Path, line: usize, reason: impl Into<String>) -> CalibError {
    CalibError::Syntax {
        path: path.to_owned(),
        line,
        reason: reason.into(),
    }
}

fn field(path: &Path, name: &str, reason: impl Into<String>) -> CalibError {
    CalibError::Field {
        path: path.to_owned(),
        field: name.to_owned(),
        reason: reason.into(),
    }
}

/// Parses a FileStorage YAML text; `path` only names the file in errors.
pub fn parse(text: &str, path: &Path) -> Result<FileStorage, CalibError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    if text.trim_start().starts_with("<?xml") || text.trim_start().starts_with("<opencv_storage") {
        return Err(syntax(
            path,
            1,
            "this is an XML FileStorage; navcam reads the YAML form (save it as .yml)",
        ));
    }
    let lines: Vec<&str> = text.lines().collect();
    let mut entries = BTreeMap::new();
    let mut i = 0;
    while i < lines.len() {
        let raw = strip_comment(lines[i]);
        let lineno = i + 1;
        i += 1;
        let t = raw.trim_end();
        if t.trim().is_empty() || t.starts_with('%') || t == "---" || t == "..." {
            continue;
        }
        if t.starts_with([' ', '\t']) {
            // Continuation of a nested value we skip (it belongs to the previous key).
            continue;
        }
        let Some(colon) = find_key_colon(t) else {
            return Err(syntax(
                path,
                lineno,
                format!("expected `key: value`, got {t:?}"),
            ));
        };
        let key = t[..colon].trim().trim_matches('"').to_owned();
        if key.is_empty() {
            return Err(syntax(path, lineno, "empty key"));
        }
        let rest = t[colon + 1..].trim();
        // The value's own text: the rest of this line plus every following indented line.
        let mut block = String::from(rest);
        while i < lines.len() {
            let l = strip_comment(lines[i]);
            if l.trim().is_empty() {
                i += 1;
                continue;
            }
            if !l.starts_with([' ', '\t']) {
                break;
            }
            block.push('\n');
            block.push_str(l.trim());
            i += 1;
        }
        let node = if rest.starts_with("!!opencv-matrix") {
            let body = &block["!!opencv-matrix".len()..];
            Node::Matrix(parse_matrix(body, path, &key, lineno)?)
        } else if rest.starts_with("!!") {
            Node::Other(format!(
                "tag {}",
                rest.split_whitespace().next().unwrap_or(rest)
            ))
        } else if rest.is_empty() || rest.starts_with('{') {
            Node::Other("a nested map".into())
        } else if rest.starts_with('[') {
            match parse_number_list(&block) {
                Ok(v) => Node::Seq(v),
                Err(_) => Node::Other("a sequence".into()),
            }
        } else {
            Node::Scalar(unquote(rest).to_owned())
        };
        if entries.insert(key.clone(), (lineno, node)).is_some() {
            return Err(syntax(path, lineno, format!("key {key:?} appears twice")));
        }
    }
    Ok(FileStorage {
        path: path.to_owned(),
        entries,
    })
}

fn strip_comment(line: &str) -> &str {
    // OpenCV never writes '#' inside values except in quoted strings; keep quoted parts.
    let mut in_quote = false;
    for (i, c) in line.char_indices() {
        match c {
            '"' => in_quote = !in_quote,
            '#' if !in_quote => return &line[..i],
            _ => {}
        }
    }
    line
}

fn find_key_colon(t: &str) -> Option<usize> {
    // The first ':' followed by a space or the end of line (keys have no spaces in OpenCV).
    let b = t.as_bytes();
    (0..b.len())
        .find(|&i| b[i] == b':' && (i + 1 == b.len() || b[i + 1] == b' ' || b[i + 1] == b'\t'))
}

fn unquote(s: &str) -> &str {
    let s = s.trim();
    if s.len() >= 2
        && ((s.starts_with('"') && s.ends_with('"')) || (s.starts_with('\'') && s.ends_with('\'')))
    {
        &s[1..s.len() - 1]
    } else {
        s
    }
}

fn parse_number(tok: &str) -> Result<f64, String> {
    let t = tok.trim();
    match t {
        ".Inf" | ".inf" | "+.Inf" => return Ok(f64::INFINITY),
        "-.Inf" | "-.inf" => return Ok(f64::NEG_INFINITY),
        ".NaN" | ".nan" => return Ok(f64::NAN),
        _ => {}
    }
    t.parse::<f64>()
        .map_err(|_| format!("{t:?} is not a number"))
}

fn parse_number_list(s: &str) -> Result<Vec<f64>, String> {
    let s = s.trim();
    let inner = s
        .strip_prefix('[')
        .and_then(|s| s.strip_suffix(']'))
        .ok_or_else(|| "expected a [ ... ] list".to_string())?;
    inner
        .split([',', '\n', ' ', '\t'])
        .filter(|t| !t.is_empty())
        .map(parse_number)
        .collect()
}

/// Parses the body after `!!opencv-matrix`: `rows`, `cols`, `dt`, `data` in block style (one
/// per line, `data` possibly continued) or flow style (`{ rows: 3, ... }`).
fn parse_matrix(body: &str, path: &Path, name: &str, line: usize) -> Result<Matrix, CalibError> {
    let body = body.trim();
    let body = body
        .strip_prefix('{')
        .and_then(|b| b.strip_suffix('}'))
        .unwrap_or(body);
    let mut rows = None;
    let mut cols = None;
    let mut dt = None;
    let mut data = None;
    let mut rest = body;
    while !rest.trim().is_empty() {
        let r = rest.trim_start_matches([' ', '\n', '\t', ',']);
        let Some(colon) = r.find(':') else {
            return Err(field(
                path,
                name,
                format!(
                    "cannot read matrix entry {:?} (line {line})",
                    r.lines().next().unwrap_or(r)
                ),
            ));
        };
        let key = r[..colon].trim();
        let after = r[colon + 1..].trim_start();
        let (value, next) = if after.starts_with('[') {
            let end = after
                .find(']')
                .ok_or_else(|| field(path, name, "`data` list is not closed with ']'"))?;
            (&after[..=end], &after[end + 1..])
        } else {
            let end = after.find([',', '\n']).unwrap_or(after.len());
            (&after[..end], &after[end..])
        };
        let value = value.trim();
        match key {
            "rows" | "cols" => {
                let n: usize = value
                    .parse()
                    .map_err(|_| field(path, name, format!("`{key}` is {value:?}, not a count")))?;
                if key == "rows" {
                    rows = Some(n)
                } else {
                    cols = Some(n)
                }
            }
            "dt" => dt = Some(unquote(value).to_owned()),
            "data" => {
                data = Some(
                    parse_number_list(value)
                        .map_err(|e| field(path, name, format!("`data`: {e}")))?,
                )
            }
            other => {
                return Err(field(
                    path,
                    name,
                    format!("unexpected matrix entry `{other}`"),
                ));
            }
        }
        rest = next;
    }
    let rows = rows.ok_or_else(|| field(path, name, "matrix has no `rows`"))?;
    let cols = cols.ok_or_else(|| field(path, name, "matrix has no `cols`"))?;
    let dt = dt.ok_or_else(|| field(path, name, "matrix has no `dt`"))?;
    if !matches!(dt.as_str(), "d" | "f" | "i" | "u" | "s" | "w" | "c") {
        return Err(field(
            path,
            name,
            format!("element type `dt: {dt}` is not a single-channel number type"),
        ));
    }
    let data = data.ok_or_else(|| field(path, name, "matrix has no `data`"))?;
    if data.len() != rows * cols {
        return Err(field(
            path,
            name,
            format!(
                "{rows}x{cols} matrix needs {} values, `data` has {}",
                rows * cols,
                data.len()
            ),
        ));
    }
    Ok(Matrix { rows, cols, data })
}

impl FileStorage {
    /// Reads and parses a file.
    pub fn load(path: &Path) -> Result<Self, CalibError> {
        let bytes = std::fs::read(path).map_err(|source| CalibError::Io {
            path: path.to_owned(),
            source,
        })?;
        let text =
            String::from_utf8(bytes).map_err(|_| syntax(path, 1, "file is not UTF-8 text"))?;
        parse(&text, path)
    }

    pub fn contains(&self, key: &str) -> bool {
        self.entries.contains_key(key)
    }

    /// The matrix `key`, checked to be `rows x cols`, or an error naming the field.
    pub fn matrix(&self, key: &str, rows: usize, cols: usize) -> Result<Matrix, CalibError> {
        let m = self.any_matrix(key)?;
        let is_vector = |r: usize, c: usize| r == 1 || c == 1;
        // Vectors may be stored as rows or columns.
        if (m.rows, m.cols) == (rows, cols)
            || (is_vector(rows, cols) && is_vector(m.rows, m.cols) && m.data.len() == rows * cols)
        {
            return Ok(Matrix {
                rows,
                cols,
                data: m.data,
            });
        }
        Err(field(
            &self.path,
            key,
            format!(
                "expected a {rows}x{cols} matrix, found {}x{}",
                m.rows, m.cols
            ),
        ))
    }

    /// The matrix `key` of any shape.
    pub fn any_matrix(&self, key: &str) -> Result<Matrix, CalibError> {
        match self.entries.get(key) {
            None => Err(CalibError::Missing {
                path: self.path.clone(),
                field: key.to_owned(),
            }),
            Some((_, Node::Matrix(m))) => {
                if let Some(bad) = m.data.iter().find(|v| !v.is_finite()) {
                    return Err(field(&self.path, key, format!("contains {bad}")));
                }
                Ok(m.clone())
            }
            Some((line, other)) => Err(field(
                &self.path,
                key,
                format!(
                    "line {line}: expected !!opencv-matrix, found {}",
                    describe(other)
                ),
            )),
        }
    }

    /// The number `key`, if present.
    pub fn number(&self, key: &str) -> Result<Option<f64>, CalibError> {
        match self.entries.get(key) {
            None => Ok(None),
            Some((_, Node::Scalar(s))) => parse_number(s)
                .map(Some)
                .map_err(|e| field(&self.path, key, e)),
            Some((line, other)) => Err(field(
                &self.path,
                key,
                format!("line {line}: expected a number, found {}", describe(other)),
            )),
        }
    }

    /// The string `key`, if present.
    pub fn string(&self, key: &str) -> Result<Option<String>, CalibError> {
        match self.entries.get(key) {
            None => Ok(None),
            Some((_, Node::Scalar(s))) => Ok(Some(s.clone())),
            Some((line, other)) => Err(field(
                &self.path,
                key,
                format!("line {line}: expected a string, found {}", describe(other)),
            )),
        }
    }

    /// The number sequence `key`, if present.
    pub fn seq(&self, key: &str) -> Result<Option<Vec<f64>>, CalibError> {
        match self.entries.get(key) {
            None => Ok(None),
            Some((_, Node::Seq(v))) => Ok(Some(v.clone())),
            Some((line, other)) => Err(field(
                &self.path,
                key,
                format!(
                    "line {line}: expected a [ ... ] list, found {}",
                    describe(other)
                ),
            )),
        }
    }
}

fn describe(n: &Node) -> String {
    match n {
        Node::Scalar(s) => format!("scalar {s:?}"),
        Node::Seq(v) => format!("a list of {} numbers", v.len()),
        Node::Matrix(m) => format!("a {}x{} matrix", m.rows, m.cols),
        Node::Other(w) => w.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> Result<FileStorage, CalibError> {
        parse(s, Path::new("test.yml"))
    }

    #[test]
    fn reads_opencv4_header_block_matrix_and_scalars() {
        let fs = p("%YAML:1.0\n---\nimage_width: 640\nname: \"rig one\"\nM1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 0., 2.5e+02, 0.,\n       1.0, -3, 0., 0., 1. ]\nsize: [ 640, 480 ]\n")
            .unwrap();
        assert_eq!(fs.number("image_width").unwrap(), Some(640.0));
        assert_eq!(fs.string("name").unwrap().as_deref(), Some("rig one"));
        let m = fs.matrix("M1", 3, 3).unwrap();
        assert_eq!(m.data, vec![1.0, 0.0, 250.0, 0.0, 1.0, -3.0, 0.0, 0.0, 1.0]);
        assert_eq!(fs.seq("size").unwrap(), Some(vec![640.0, 480.0]));
    }

    #[test]
    fn reads_flow_style_matrix_and_column_vectors() {
        let fs = p("%YAML 1.2\n---\nT: !!opencv-matrix { rows: 3, cols: 1, dt: d, data: [ -3.3, 0.04, 0.0 ] }\n")
            .unwrap();
        let t = fs.matrix("T", 1, 3).unwrap();
        assert_eq!(t.data, vec![-3.3, 0.04, 0.0]);
    }

    #[test]
    fn errors_name_the_field() {
        let e = p("M1: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [ 1, 2 ]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("M1") && e.contains("needs 9 values"), "{e}");
        let e = p("D1: !!opencv-matrix\n  rows: 1\n  cols: 2\n  dt: d\n  data: [ 1, x ]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("D1") && e.contains("\"x\""), "{e}");
        let e = p("R: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: 3d\n  data: [ 1 ]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`R`") || e.contains("R:"), "{e}");
        let fs = p("M1: 5\n").unwrap();
        let e = fs.matrix("M1", 3, 3).unwrap_err().to_string();
        assert!(
            e.contains("M1") && e.contains("expected !!opencv-matrix"),
            "{e}"
        );
        let e = fs.matrix("M2", 3, 3).unwrap_err().to_string();
        assert!(e.contains("M2") && e.contains("missing"), "{e}");
        let e = p("just some text\n").unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
        let e = p("<?xml version=\"1.0\"?>\n<opencv_storage>\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("XML"), "{e}");
    }

    #[test]
    fn skips_nested_and_unknown_values() {
        let fs = p("%YAML:1.0\nimagelist:\n   - \"a.jpg\"\n   - \"b.jpg\"\nother: !!opencv-nd-matrix\n  sizes: [1]\nx: 1\n")
            .unwrap();
        assert_eq!(fs.number("x").unwrap(), Some(1.0));
        assert!(fs.any_matrix("other").is_err());
        assert!(fs.contains("imagelist"));
    }
}
