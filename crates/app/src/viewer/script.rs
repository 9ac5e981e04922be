//! `--script FILE`: timed viewer actions, so a session can be replayed (tests, bug reports).
//!
//! One action per line, `#` starts a comment, blank lines are ignored:
//! ```text
//! <seconds> preset NAME                 # jump to a preset's camera
//! <seconds> camera X Y Z YAW PITCH      # absolute camera (world voxels, degrees)
//! <seconds> move FORWARD RIGHT UP       # relative move in voxels along the camera axes
//! <seconds> look DYAW DPITCH            # turn by degrees
//! <seconds> backend wgpu|ocl|cpu        # live backend switch
//! <seconds> brush add|remove|smooth|flatten RADIUS STRENGTH
//! <seconds> click PX PY                 # brush click at a window pixel
//! <seconds> stroke X0 Y0 Z0 X1 Y1 Z1    # the brush swept along a line (world voxels): a tunnel
//! <seconds> screenshot PATH.png         # the next rendered frame, at render resolution
//! <seconds> save PATH.isoterra          # save the world
//! <seconds> memory                      # print resident memory: `viewer: rss N KiB`
//! <seconds> readback                    # print the last frame's read-back: `viewer: read-back N bytes ...`
//! <seconds> steps                       # count steps per ray of the view (one full frame read back)
//! <seconds> walk                        # walk mode on/off (the G key)
//! <seconds> hold KEY SECONDS            # hold w|a|s|d|q|e|space|shift (walks in walk mode)
//! <seconds> walker                      # print the walker's feet: `viewer: walker at X Y Z (...)`
//! <seconds> balls                       # the ball demo on/off (the B key)
//! <seconds> help                        # the key-help overlay on/off (F1 or ?)
//! <seconds> panel                       # the side panel shown/hidden (Tab)
//! <seconds> open PATH                   # open a .isoterra, .png or .npy as if dropped on the window
//! <seconds> resize W H                  # the window's inner size in pixels
//! <seconds> quit
//! ```
//! Times are seconds since start and must not decrease. An action runs once its time has come
//! *and* a frame has been rendered since the previous action, so a slow backend cannot skip
//! frames that a screenshot depends on. While a `hold` holds its key, the next line waits: a hold
//! lasts SECONDS of frame time (the time the camera or the walker moved by), so a scripted walk
//! goes as far on a slow machine as on a fast one. Every line is an [`Action`], executed by the same
//! `State::apply` as the panel's widgets and the keys.

use anyhow::{bail, Context, Result};

pub use super::action::Action;
use super::action::HOLD_KEYS;
use crate::backends::BackendKind;
use crate::edit_glue::BrushKind;

#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    pub at: f64,
    pub action: Action,
    pub line: usize,
}

pub fn parse(text: &str) -> Result<Vec<Step>> {
    let mut out: Vec<Step> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.split('#').next().unwrap_or("").trim();
        if l.is_empty() {
            continue;
        }
        let w: Vec<&str> = l.split_whitespace().collect();
        let at: f64 = w[0]
            .parse()
            .with_context(|| format!("line {line}: `{}` is not a time in seconds", w[0]))?;
        if !at.is_finite() || at < 0.0 {
            bail!("line {line}: time {at} must be a non-negative number");
        }
        if out.last().is_some_and(|s| s.at > at) {
            bail!("line {line}: times must not decrease");
        }
        let nums = |n: usize| -> Result<Vec<f64>> {
            if w.len() != 2 + n {
                bail!("line {line}: `{}` takes {n} numbers", w[1]);
            }
            w[2..]
                .iter()
                .map(|s| {
                    let v: f64 = s
                        .parse()
                        .with_context(|| format!("line {line}: `{s}` is not a number"))?;
                    if v.is_finite() {
                        Ok(v)
                    } else {
                        bail!("line {line}: `{s}` is not finite")
                    }
                })
                .collect()
        };
        let word = |n: usize| -> Result<&str> {
            w.get(n)
                .copied()
                .with_context(|| format!("line {line}: `{}` needs an argument", w[1]))
        };
        let action = match *w
            .get(1)
            .with_context(|| format!("line {line}: missing action"))?
        {
            "preset" => Action::Preset(word(2)?.into()),
            "camera" => {
                let v = nums(5)?;
                Action::Camera([v[0], v[1], v[2]], v[3], v[4])
            }
            "move" => {
                let v = nums(3)?;
                Action::Move(v[0], v[1], v[2])
            }
            "look" => {
                let v = nums(2)?;
                Action::Look(v[0], v[1])
            }
            "backend" => {
                let b = word(2)?;
                match BackendKind::ALL.into_iter().find(|k| k.name() == b) {
                    Some(k) => Action::Backend(k),
                    None => bail!("line {line}: unknown backend `{b}` (wgpu, ocl, cpu)"),
                }
            }
            "brush" => {
                let kind = word(2)?;
                let Some(kind) = BrushKind::parse(kind) else {
                    bail!("line {line}: unknown brush `{kind}`");
                };
                if w.len() != 5 {
                    bail!("line {line}: brush KIND RADIUS STRENGTH");
                }
                let r: f64 = w[3]
                    .parse()
                    .with_context(|| format!("line {line}: bad radius"))?;
                let s: f64 = w[4]
                    .parse()
                    .with_context(|| format!("line {line}: bad strength"))?;
                if !(r.is_finite()
                    && r > 0.0
                    && r <= 256.0
                    && s.is_finite()
                    && (0.0..=1.0).contains(&s))
                {
                    bail!("line {line}: radius must be in (0, 256], strength in [0, 1]");
                }
                Action::Brush(kind, r as f32, s as f32)
            }
            "click" => {
                let v = nums(2)?;
                Action::Click(v[0], v[1])
            }
            "stroke" => {
                let v = nums(6)?;
                Action::Stroke([v[0], v[1], v[2]], [v[3], v[4], v[5]])
            }
            "screenshot" => Action::Screenshot(word(2)?.into()),
            "save" => Action::Save(word(2)?.into()),
            "memory" => Action::Memory,
            "readback" => Action::ReadBack,
            "steps" => Action::Steps,
            "walk" => Action::Walk,
            "walker" => Action::Walker,
            "hold" => {
                let name = word(2)?;
                let Some(&(_, key)) = HOLD_KEYS.iter().find(|(n, _)| *n == name) else {
                    bail!(
                        "line {line}: `hold` takes w, a, s, d, q, e, space or shift, not `{name}`"
                    );
                };
                if w.len() != 4 {
                    bail!("line {line}: hold KEY SECONDS");
                }
                let secs: f64 = w[3]
                    .parse()
                    .with_context(|| format!("line {line}: `{}` is not a number", w[3]))?;
                if !(secs.is_finite() && secs > 0.0 && secs <= 600.0) {
                    bail!("line {line}: a key is held for (0, 600] seconds");
                }
                Action::Hold(key, secs)
            }
            "balls" => Action::Balls,
            "help" => Action::Help,
            "panel" => Action::Panel,
            "open" => Action::Open(word(2)?.into()),
            "resize" => {
                let v = nums(2)?;
                if !v.iter().all(|x| (64.0..=16384.0).contains(x)) {
                    bail!("line {line}: resize W H, each 64..=16384 pixels");
                }
                Action::Resize(v[0] as u32, v[1] as u32)
            }
            "quit" => Action::Quit,
            a => bail!("line {line}: unknown action `{a}`"),
        };
        out.push(Step { at, action, line });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_action_and_rejects_nonsense() {
        let s = parse(
            "0 preset overview\n0.5 camera 1 2 3 45 -10 # c\n\n1 move 1 0 0\n1 look 5 0\n2 backend ocl\n\
             2 brush remove 6 0.8\n3 click 100 80\n4 screenshot a.png\n4 save w.isoterra\n\
             4 help\n4 panel\n4 open w.isoterra\n4 resize 800 600\n5 quit\n\
             6 stroke 1 2 3 4 5 6\n6 walk\n6 hold w 2.5\n8 walker\n",
        )
        .unwrap();
        assert_eq!(s.len(), 18);
        assert_eq!(s[5].action, Action::Brush(BrushKind::Remove, 6.0, 0.8));
        assert_eq!(
            s[14].action,
            Action::Stroke([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
        );
        assert_eq!(
            s[16].action,
            Action::Hold(winit::keyboard::KeyCode::KeyW, 2.5)
        );
        assert_eq!(s[17].action, Action::Walker);
        assert_eq!(s[1].action, Action::Camera([1.0, 2.0, 3.0], 45.0, -10.0));
        assert_eq!(s[12].action, Action::Resize(800, 600));
        assert_eq!(s[11].action, Action::Open("w.isoterra".into()));
        assert_eq!(s[13].action, Action::Quit);
        let s = parse("1 brush add 2 1\n").unwrap();
        assert_eq!(s[0].action, Action::Brush(BrushKind::Add, 2.0, 1.0));
        for bad in [
            "x preset a",
            "1 fly",
            "2 quit\n1 quit",
            "1 backend vulkan",
            "1 move 1 2",
            "1 brush melt 1 1",
            "1 camera 1 2 3 4 NaN",
            "1 open",
            "1 resize 10 10",
            "1 stroke 1 2 3 4 5",
            "1 hold x 1",
            "1 hold w",
            "1 hold w 0",
            "1 hold w inf",
        ] {
            assert!(parse(bad).is_err(), "{bad}");
        }
    }
}
