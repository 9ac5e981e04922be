//! A tiny line-based preprocessor for the WGSL kernels, driven by [`KernelConfig::defines`].
//!
//! Directives (a line whose first non-blank character is `#`; WGSL itself never uses `#`):
//! `#ifdef NAME`, `#ifndef NAME`, `#if EXPR`, `#elif EXPR`, `#else`, `#endif`. `EXPR` is
//! `TERM (|| TERM)*`, `TERM` is `ATOM (&& ATOM)*`, and `ATOM` is `NAME` (defined), `!NAME` (not
//! defined), `NAME == VALUE` or `NAME != VALUE`, where `VALUE` is an unsigned integer (optional `u`) or
//! the name of a shared `u32` constant (`PRECISION_F16`, `METHOD_EXACT`, ...). No parentheses, no
//! macro expansion, no `#include`: files are concatenated in a fixed order by the caller.
//!
//! Contract: every `NAME` in a directive must be one of [`KernelConfig::known_defines`], checked in
//! active *and* inactive regions (a typo in a rarely compiled branch is found by every variant), and
//! conditionals must balance within each file; errors name the original `file:line`. The output keeps
//! a line map so that naga's errors on the composed text are reported at the original file and line.
//! Every define is also emitted as `const NAME: u32 = VALUEu;` at the top, so code may read values
//! such as `NEUBAUER_ITERS`.
//!
//! [`KernelConfig::defines`]: terrain_core::KernelConfig::defines
//! [`KernelConfig::known_defines`]: terrain_core::KernelConfig::known_defines

use std::collections::HashMap;

use terrain_core::layout::{shared_constants, ConstValue};
use terrain_core::KernelConfig;

/// A preprocessor failure, at the original file and line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PreprocessError {
    /// A directive names a define that `KernelConfig::known_defines()` does not list.
    #[error("{file}:{line}: unknown define `{name}` (known: {known})")]
    UnknownDefine {
        file: String,
        line: usize,
        name: String,
        known: String,
    },
    /// A directive that is not one of the supported ones.
    #[error("{file}:{line}: unknown directive `#{directive}`")]
    UnknownDirective {
        file: String,
        line: usize,
        directive: String,
    },
    /// A malformed expression, a stray `#else`/`#elif`/`#endif`, or a value that is neither a number
    /// nor a shared constant.
    #[error("{file}:{line}: {message}")]
    Syntax {
        file: String,
        line: usize,
        message: String,
    },
    /// An `#if`/`#ifdef`/`#ifndef` without its `#endif` before the end of the file.
    #[error("{file}:{line}: conditional opened here is not closed by `#endif` before the end of the file")]
    Unterminated { file: String, line: usize },
    /// A define handed to the preprocessor that is not a known define or has a non-integer value.
    #[error("define `{name}={value}` is not a known define with an unsigned integer value")]
    BadDefine { name: String, value: String },
}

/// Composed source text with a map from its lines back to the original files.
#[derive(Debug, Clone, Default)]
pub struct Composed {
    pub text: String,
    /// Per line of `text` (0-based): the original file name and 1-based line.
    pub line_map: Vec<(String, usize)>,
}

impl Composed {
    /// Original `(file, line)` of 1-based composed line `line`.
    pub fn origin(&self, line: usize) -> Option<(&str, usize)> {
        line.checked_sub(1)
            .and_then(|i| self.line_map.get(i))
            .map(|(f, l)| (f.as_str(), *l))
    }

    fn push_line(&mut self, file: &str, line: usize, text: &str) {
        self.text.push_str(text);
        self.text.push('\n');
        self.line_map.push((file.to_string(), line));
    }
}

struct Frame {
    /// Whether the enclosing region is active.
    parent: bool,
    /// Whether some branch of this conditional was taken already.
    taken: bool,
    /// Whether the current branch is active.
    active: bool,
    seen_else: bool,
    line: usize,
}

struct Ctx<'a> {
    file: &'a str,
    line: usize,
    defines: &'a HashMap<String, String>,
    known: &'a [&'static str],
    consts: &'a HashMap<&'static str, u32>,
}

impl Ctx<'_> {
    fn syntax(&self, message: impl Into<String>) -> PreprocessError {
        PreprocessError::Syntax {
            file: self.file.into(),
            line: self.line,
            message: message.into(),
        }
    }

    fn check_name(&self, name: &str) -> Result<(), PreprocessError> {
        if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(self.syntax(format!("expected a define name, found `{name}`")));
        }
        if !self.known.contains(&name) {
            return Err(PreprocessError::UnknownDefine {
                file: self.file.into(),
                line: self.line,
                name: name.into(),
                known: self.known.join(", "),
            });
        }
        Ok(())
    }

    fn value(&self, v: &str) -> Result<u32, PreprocessError> {
        let digits = v.strip_suffix('u').unwrap_or(v);
        if let Ok(x) = digits.parse::<u32>() {
            return Ok(x);
        }
        self.consts.get(v).copied().ok_or_else(|| {
            self.syntax(format!(
                "`{v}` is neither an unsigned integer nor a shared u32 constant"
            ))
        })
    }

    fn atom(&self, a: &str) -> Result<bool, PreprocessError> {
        let a = a.trim();
        for (op, eq) in [("==", true), ("!=", false)] {
            if let Some((name, value)) = a.split_once(op) {
                let name = name.trim();
                self.check_name(name)?;
                let want = self.value(value.trim())?;
                let have = self.defines.get(name).and_then(|v| v.parse::<u32>().ok());
                return Ok(match have {
                    Some(h) => (h == want) == eq,
                    None => !eq,
                });
            }
        }
        if let Some(name) = a.strip_prefix('!') {
            let name = name.trim();
            self.check_name(name)?;
            return Ok(!self.defines.contains_key(name));
        }
        self.check_name(a)?;
        Ok(self.defines.contains_key(a))
    }

    /// Evaluates `expr`, checking every name (no short-circuit, so every name is validated).
    fn expr(&self, expr: &str) -> Result<bool, PreprocessError> {
        if expr.trim().is_empty() {
            return Err(self.syntax("missing condition"));
        }
        if expr.contains('(') || expr.contains(')') {
            return Err(self.syntax("parentheses are not supported in conditions"));
        }
        let mut any = false;
        for term in expr.split("||") {
            let mut all = true;
            for atom in term.split("&&") {
                if atom.trim().is_empty() {
                    return Err(self.syntax(format!("empty operand in `{}`", expr.trim())));
                }
                all &= self.atom(atom)?;
            }
            any |= all;
        }
        Ok(any)
    }
}

/// Preprocesses `sources` (`(file name, text)`, concatenated in this order) with `defines`.
pub fn preprocess(
    sources: &[(&str, &str)],
    defines: &[(String, String)],
) -> Result<Composed, PreprocessError> {
    let known = KernelConfig::known_defines();
    let consts: HashMap<&'static str, u32> = shared_constants()
        .into_iter()
        .filter_map(|(n, v)| match v {
            ConstValue::U32(x) => Some((n, x)),
            ConstValue::F32(_) => None,
        })
        .collect();
    let mut map = HashMap::new();
    let mut out = Composed::default();
    for (name, value) in defines {
        let Ok(v) = value.parse::<u32>() else {
            return Err(PreprocessError::BadDefine {
                name: name.clone(),
                value: value.clone(),
            });
        };
        if !known.contains(&name.as_str()) {
            return Err(PreprocessError::BadDefine {
                name: name.clone(),
                value: value.clone(),
            });
        }
        map.insert(name.clone(), value.clone());
        out.push_line(
            "<defines>",
            out.line_map.len() + 1,
            &format!("const {name}: u32 = {v}u;"),
        );
    }
    for (file, text) in sources {
        let mut stack: Vec<Frame> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let ctx = Ctx {
                file,
                line,
                defines: &map,
                known: &known,
                consts: &consts,
            };
            let active = stack.last().is_none_or(|f| f.active);
            let Some(directive) = raw.trim_start().strip_prefix('#') else {
                if active {
                    out.push_line(file, line, raw);
                }
                continue;
            };
            let directive = directive.trim();
            let (word, rest) = directive
                .split_once(char::is_whitespace)
                .unwrap_or((directive, ""));
            let rest = rest.trim();
            match word {
                "ifdef" | "ifndef" => {
                    ctx.check_name(rest)?;
                    let defined = map.contains_key(rest);
                    let cond = if word == "ifdef" { defined } else { !defined };
                    stack.push(Frame {
                        parent: active,
                        taken: cond,
                        active: active && cond,
                        seen_else: false,
                        line,
                    });
                }
                "if" => {
                    let cond = ctx.expr(rest)?;
                    stack.push(Frame {
                        parent: active,
                        taken: cond,
                        active: active && cond,
                        seen_else: false,
                        line,
                    });
                }
                "elif" => {
                    let cond = ctx.expr(rest)?;
                    let f = stack
                        .last_mut()
                        .ok_or_else(|| ctx.syntax("`#elif` without `#if`"))?;
                    if f.seen_else {
                        return Err(ctx.syntax("`#elif` after `#else`"));
                    }
                    f.active = f.parent && !f.taken && cond;
                    f.taken |= cond;
                }
                "else" => {
                    if !rest.is_empty() {
                        return Err(ctx.syntax("`#else` takes no argument"));
                    }
                    let f = stack
                        .last_mut()
                        .ok_or_else(|| ctx.syntax("`#else` without `#if`"))?;
                    if f.seen_else {
                        return Err(ctx.syntax("second `#else`"));
                    }
                    f.seen_else = true;
                    f.active = f.parent && !f.taken;
                    f.taken = true;
                }
                "endif" => {
                    if !rest.is_empty() {
                        return Err(ctx.syntax("`#endif` takes no argument"));
                    }
                    stack
                        .pop()
                        .ok_or_else(|| ctx.syntax("`#endif` without `#if`"))?;
                }
                _ => {
                    return Err(PreprocessError::UnknownDirective {
                        file: file.to_string(),
                        line,
                        directive: word.to_string(),
                    })
                }
            }
        }
        if let Some(f) = stack.last() {
            return Err(PreprocessError::Unterminated {
                file: file.to_string(),
                line: f.line,
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn defs(d: &[(&str, &str)]) -> Vec<(String, String)> {
        d.iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect()
    }

    fn body(c: &Composed) -> Vec<&str> {
        c.text
            .lines()
            .filter(|l| !l.starts_with("const "))
            .collect()
    }

    #[test]
    fn branches_select_lines() {
        let src = "a\n#ifdef FEAT_WATER\nw\n#else\nnw\n#endif\n#if PRECISION == PRECISION_U8 || GENERIC\nu8\n#elif PRECISION == 1\nf16\n#else\nother\n#endif\nz\n";
        let c = preprocess(&[("t.wgsl", src)], &defs(&[("PRECISION", "1")])).unwrap();
        assert_eq!(body(&c), ["a", "nw", "f16", "z"]);
        let c = preprocess(
            &[("t.wgsl", src)],
            &defs(&[("PRECISION", "3"), ("FEAT_WATER", "1")]),
        )
        .unwrap();
        assert_eq!(body(&c), ["a", "w", "u8", "z"]);
        assert_eq!(c.origin(c.line_map.len()), Some(("t.wgsl", 14)));
    }

    #[test]
    fn nested_inactive_regions_stay_inactive() {
        let src = "#ifdef GENERIC\n#ifdef FEAT_CUBE\nx\n#else\ny\n#endif\n#endif\nz\n";
        let c = preprocess(&[("t.wgsl", src)], &defs(&[("FEAT_CUBE", "1")])).unwrap();
        assert_eq!(body(&c), ["z"]);
    }

    #[test]
    fn errors_name_file_and_line() {
        let e = preprocess(&[("a.wgsl", "x\n#ifdef FEAT_WATTER\n#endif\n")], &[]).unwrap_err();
        assert!(
            matches!(&e, PreprocessError::UnknownDefine { file, line: 2, name, .. } if file == "a.wgsl" && name == "FEAT_WATTER"),
            "{e}"
        );
        // Inactive regions are checked too.
        let e = preprocess(
            &[("b.wgsl", "#ifdef GENERIC\n#if METOD == 1\n#endif\n#endif\n")],
            &[],
        )
        .unwrap_err();
        assert!(
            matches!(e, PreprocessError::UnknownDefine { line: 2, .. }),
            "{e}"
        );
        let e = preprocess(&[("c.wgsl", "#ifdef GENERIC\n")], &[]).unwrap_err();
        assert!(
            matches!(e, PreprocessError::Unterminated { line: 1, .. }),
            "{e}"
        );
        let e = preprocess(&[("d.wgsl", "#endif\n")], &[]).unwrap_err();
        assert!(matches!(e, PreprocessError::Syntax { line: 1, .. }), "{e}");
        let e = preprocess(&[("e.wgsl", "#include \"x.wgsl\"\n")], &[]).unwrap_err();
        assert!(matches!(e, PreprocessError::UnknownDirective { .. }), "{e}");
        let e = preprocess(&[("f.wgsl", "#if METHOD == METHOD_CUBIC\n#endif\n")], &[]).unwrap_err();
        assert!(matches!(e, PreprocessError::Syntax { .. }), "{e}");
        let e = preprocess(&[], &defs(&[("FEAT_X", "1")])).unwrap_err();
        assert!(matches!(e, PreprocessError::BadDefine { .. }), "{e}");
    }
}
