//! The viewer's remembered settings: a small TOML file read at start and written when the window
//! closes, so the panel, brush, render scale and speed come back as they were.
//!
//! Where: `ISOTERRA_VIEWER_CONFIG` (a file path; tests point it into a temporary directory, never
//! at the user's home), else `$XDG_CONFIG_HOME/isoterra/viewer.toml`, else
//! `$HOME/.config/isoterra/viewer.toml`. A missing file is the defaults; a file that does not read
//! or parse is reported as a warning and the defaults are used (it is replaced on exit); a failed
//! write is a warning too. Unknown keys are ignored and missing keys take their defaults, so the
//! file survives versions that add or drop a setting.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::edit_glue::{BrushKind, BrushSettings};

/// The environment variable that names the settings file (overriding the config directory).
pub const CONFIG_ENV: &str = "ISOTERRA_VIEWER_CONFIG";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ViewerSettings {
    /// The side panel is shown (Tab toggles it).
    pub panel_open: bool,
    /// Render resolution as a fraction of the window.
    pub render_scale: f32,
    /// Extra fraction for the CPU backend.
    pub cpu_scale: f32,
    /// Kernels specialised to the scene's features (else the generic kernel).
    pub specialised: bool,
    /// Brush: remove, add, smooth or flatten.
    pub brush_kind: String,
    pub brush_radius: f32,
    pub brush_strength: f32,
    pub brush_falloff: f32,
    /// Fly speed in voxels per second (`None`: from the world's size).
    pub fly_speed: Option<f64>,
    /// Vertical field of view in degrees (`None`: the scene's).
    pub fov_y_deg: Option<f64>,
}

impl Default for ViewerSettings {
    fn default() -> Self {
        let b = BrushSettings::default();
        ViewerSettings {
            panel_open: true,
            render_scale: 1.0,
            cpu_scale: 0.35,
            specialised: true,
            brush_kind: b.kind.label().into(),
            brush_radius: b.radius,
            brush_strength: b.strength,
            brush_falloff: b.falloff,
            fly_speed: None,
            fov_y_deg: None,
        }
    }
}

impl ViewerSettings {
    /// The brush these settings describe, each value clamped to what the panel offers.
    pub fn brush(&self) -> BrushSettings {
        let d = BrushSettings::default();
        let ok = |v: f32, lo: f32, hi: f32, def: f32| {
            if v.is_finite() {
                v.clamp(lo, hi)
            } else {
                def
            }
        };
        BrushSettings {
            kind: BrushKind::parse(&self.brush_kind).unwrap_or(d.kind),
            radius: ok(self.brush_radius, 1.0, 64.0, d.radius),
            strength: ok(self.brush_strength, 0.0, 1.0, d.strength),
            falloff: ok(self.brush_falloff, 0.0, 1.0, d.falloff),
        }
    }

    /// Render scales clamped to the panel's range (a hand-edited 0 or NaN would render nothing).
    pub fn scales(&self) -> (f32, f32) {
        let ok = |v: f32, def: f32| {
            if v.is_finite() {
                v.clamp(0.1, 1.0)
            } else {
                def
            }
        };
        (ok(self.render_scale, 1.0), ok(self.cpu_scale, 0.35))
    }
}

/// The settings file's path (see the module docs); `None` when neither the override, the config
/// directory nor a home directory is known.
pub fn path() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os(CONFIG_ENV).filter(|p| !p.is_empty()) {
        return Some(PathBuf::from(p));
    }
    let dir = std::env::var_os("XDG_CONFIG_HOME")
        .filter(|d| !d.is_empty() && Path::new(d).is_absolute())
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME")
                .filter(|h| !h.is_empty())
                .map(|h| PathBuf::from(h).join(".config"))
        })?;
    Some(dir.join("isoterra").join("viewer.toml"))
}

/// Reads the settings at `path`: the defaults when it is missing, and when it cannot be read or
/// parsed (with a warning naming the file and the problem).
pub fn load(path: Option<&Path>) -> ViewerSettings {
    let Some(path) = path else {
        log::debug!("viewer settings: no config directory known; not remembered");
        return ViewerSettings::default();
    };
    log::debug!("viewer settings: {}", path.display());
    match std::fs::read_to_string(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => ViewerSettings::default(),
        Err(e) => {
            log::warn!(
                "viewer settings {}: {e}; using the defaults",
                path.display()
            );
            ViewerSettings::default()
        }
        Ok(text) => match toml::from_str(&text) {
            Ok(s) => {
                log::info!("viewer: settings from {}", path.display());
                s
            }
            Err(e) => {
                let e = e.to_string();
                log::warn!(
                    "viewer settings {} are not valid ({}); using the defaults (the file is \
                     rewritten on exit)",
                    path.display(),
                    e.lines().next().unwrap_or("").trim()
                );
                ViewerSettings::default()
            }
        },
    }
}

/// Writes the settings to `path` (creating its directory), replacing the file in one rename.
pub fn save(path: &Path, s: &ViewerSettings) -> std::io::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let text = format!(
        "# isoterra viewer settings, written when the window closes (delete the file to reset).\n{}",
        toml::to_string(s).map_err(std::io::Error::other)?
    );
    let tmp = path.with_extension(format!("toml.tmp-{}", std::process::id()));
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_round_trip_and_bad_files_give_defaults() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub").join("viewer.toml");
        assert_eq!(load(Some(&p)), ViewerSettings::default(), "missing file");
        let s = ViewerSettings {
            panel_open: false,
            render_scale: 0.5,
            brush_kind: "add".into(),
            brush_radius: 12.5,
            fly_speed: Some(42.0),
            ..Default::default()
        };
        save(&p, &s).unwrap();
        assert_eq!(load(Some(&p)), s);
        for bad in ["render_scale = \"big\"", "[[[", "panel_open = 3\n"] {
            std::fs::write(&p, bad).unwrap();
            assert_eq!(load(Some(&p)), ViewerSettings::default(), "{bad}");
        }
        // Unknown keys are ignored, missing ones default; values are clamped for use.
        std::fs::write(
            &p,
            "future_key = 1\nrender_scale = 0.0\nbrush_radius = nan\n",
        )
        .unwrap();
        let l = load(Some(&p));
        assert_eq!(l.scales(), (0.1, 0.35));
        assert_eq!(l.brush().radius, BrushSettings::default().radius);
        // A directory where the file should be: a warning, the defaults.
        assert_eq!(load(Some(dir.path())), ViewerSettings::default());
    }
}
