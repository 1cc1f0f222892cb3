//! The demo's report: one picture per frame (see [`super::view`]) under `frames/`, an
//! `index.html` that lists every frame with its decision, reason, command and stage timings,
//! and `report.json` with the same rows for scripts. Written at the edge of the pipeline (the
//! report allocates; the agent's per-frame path does not).

use super::run::{FrameEvent, RunSummary};
use super::view::ViewComposer;
use crate::decide::Action;
use crate::imageio::write_rgb;
use crate::link::Command;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ReportError {
    #[error("report {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("report: {0}")]
    Image(#[from] crate::imageio::ImageIoError),
}

/// One frame of the report.
#[derive(Clone, Debug, Serialize)]
pub struct ReportRow {
    pub seq: u64,
    pub decision: String,
    pub reason: String,
    /// The command sent because of this frame (`Move +10 deg 400 mm`, `Stop`), if any.
    pub sent: Option<String>,
    pub probs: Option<[f32; 4]>,
    pub nearest_m: Option<f32>,
    pub rectify_ms: f32,
    pub stereo_ms: f32,
    pub segment_ms: f32,
    pub classify_ms: f32,
    pub e2e_ms: f32,
    pub image: String,
}

/// Collects the frames of a run into a report directory.
pub struct Report {
    dir: PathBuf,
    composer: ViewComposer,
    rows: Vec<ReportRow>,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Short text of a decision's action.
pub fn action_text(a: &Action) -> String {
    match *a {
        Action::Move(m) => format!("Move {:+} deg {} mm", m.turn_deg, m.forward_mm),
        Action::Stop {
            then_turn_deg: Some(t),
        } => format!("Stop, then turn {t:+} deg"),
        Action::Stop {
            then_turn_deg: None,
        } => "Stop".into(),
    }
}

fn command_text(c: &Command) -> String {
    match c {
        Command::Move(m) => format!("Move {:+} deg {} mm", m.turn_deg, m.forward_mm),
        Command::Stop => "Stop".into(),
    }
}

impl Report {
    /// A report for `width` x `height` frames in `dir` (created; old frames are replaced).
    pub fn create(dir: &Path, width: usize, height: usize) -> Result<Report, ReportError> {
        let frames = dir.join("frames");
        std::fs::create_dir_all(&frames).map_err(io_err(&frames))?;
        Ok(Report {
            dir: dir.to_path_buf(),
            composer: ViewComposer::new(width, height),
            rows: Vec::new(),
        })
    }

    pub fn rows(&self) -> &[ReportRow] {
        &self.rows
    }

    /// Adds one processed frame.
    pub fn add(&mut self, ev: &FrameEvent<'_>) -> Result<(), ReportError> {
        let e2e_ms = ev.e2e.as_secs_f32() * 1e3;
        let img = self.composer.compose(
            ev.frame.seq,
            &ev.frame.left,
            ev.perceiver,
            &ev.decision,
            &ev.timings,
            e2e_ms,
        );
        let name = format!("frames/{:06}.png", ev.frame.seq);
        write_rgb(&self.dir.join(&name), img)?;
        let ms = |d: std::time::Duration| d.as_secs_f32() * 1e3;
        self.rows.push(ReportRow {
            seq: ev.frame.seq,
            decision: action_text(&ev.decision.action),
            reason: ev.decision.reason.to_string(),
            sent: ev.sent.as_ref().map(command_text),
            probs: ev.perceiver.probs(),
            nearest_m: ev.perceiver.stereo_view().and_then(|v| v.nearest_m),
            rectify_ms: ms(ev.timings.rectify),
            stereo_ms: ms(ev.timings.stereo),
            segment_ms: ms(ev.timings.segment),
            classify_ms: ms(ev.timings.classify),
            e2e_ms,
            image: name,
        });
        Ok(())
    }

    /// Writes `index.html` and `report.json`; returns the page's path.
    pub fn finish(
        &self,
        title: &str,
        summary: &RunSummary,
        notes: &[String],
    ) -> Result<PathBuf, ReportError> {
        let json_path = self.dir.join("report.json");
        let json = serde_json::json!({
            "title": title,
            "frames": self.rows,
            "stats": {
                "frames": summary.stats.frames,
                "moves_sent": summary.stats.moves_sent,
                "stops_sent": summary.stats.stops_sent,
                "moves_done": summary.stats.moves_done,
                "faults": summary.stats.faults,
                "no_acks": summary.stats.no_acks,
            },
            "notes": notes,
        });
        std::fs::write(
            &json_path,
            serde_json::to_vec_pretty(&json).unwrap_or_default(),
        )
        .map_err(io_err(&json_path))?;
        let mut h = String::new();
        let esc = |s: &str| {
            s.replace('&', "&amp;")
                .replace('<', "&lt;")
                .replace('>', "&gt;")
        };
        let _ = write!(
            h,
            "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
             <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
             <title>{t}</title><style>\
             body{{font-family:sans-serif;background:#111;color:#eee;margin:1em}}\
             table{{border-collapse:collapse}}td,th{{padding:4px 8px;border-bottom:1px solid #333;\
             vertical-align:top;text-align:left}}img{{max-width:100%;width:640px}}\
             .stop{{color:#f55}}.move{{color:#5d5}}code{{color:#adf}}</style></head><body>\
             <h1>{t}</h1>\n",
            t = esc(title)
        );
        let s = &summary.stats;
        let _ = write!(
            h,
            "<p>{} frames in {:.1} s: {} moves and {} stops sent, {} moves done, {} faults, \
             {} unacknowledged.</p>\n<ul>",
            s.frames,
            summary.elapsed.as_secs_f32(),
            s.moves_sent,
            s.stops_sent,
            s.moves_done,
            s.faults,
            s.no_acks
        );
        for n in notes {
            let _ = write!(h, "<li>{}</li>", esc(n));
        }
        h.push_str(
            "</ul>\n<p>Left: the left camera with the classifier's floor mask (green) and the \
             chosen heading; right: disparity (JET, near = red). Times are milliseconds.</p>\n\
             <table><tr><th>frame</th><th>view</th><th>decision</th></tr>\n",
        );
        for r in &self.rows {
            let class = if r.decision.starts_with("Stop") {
                "stop"
            } else {
                "move"
            };
            let probs = r.probs.map_or("-".to_string(), |p| {
                format!("L {:.2} S {:.2} R {:.2} B {:.2}", p[0], p[1], p[2], p[3])
            });
            let _ = write!(
                h,
                "<tr><td>{seq}</td><td><img src=\"{img}\" alt=\"frame {seq}\" loading=\"lazy\"></td>\
                 <td><b class=\"{class}\">{d}</b><br>{why}<br>sent: {sent}<br>classifier: {probs}<br>\
                 nearest obstacle: {near}<br>stereo {st:.1}, segment {sg:.1}, classify {cl:.1}, \
                 end to end {e2e:.1}</td></tr>",
                seq = r.seq,
                img = r.image,
                d = esc(&r.decision),
                why = esc(&r.reason),
                sent = r.sent.as_deref().unwrap_or("-"),
                near = r.nearest_m.map_or("-".into(), |m| format!("{m:.2} m")),
                st = r.stereo_ms,
                sg = r.segment_ms,
                cl = r.classify_ms,
                e2e = r.e2e_ms,
            );
            h.push('\n');
        }
        h.push_str("</table></body></html>\n");
        let page = self.dir.join("index.html");
        std::fs::write(&page, h).map_err(io_err(&page))?;
        Ok(page)
    }
}
