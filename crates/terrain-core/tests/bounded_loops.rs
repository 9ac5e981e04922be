//! "No kernel loop is unbounded", checked on the kernel texts (`shaders/wgsl`, `shaders/cl`).
//!
//! Every loop of a kernel is either a counted `for` (one counter, declared in the header, compared
//! with `<` or `<=` against a bound, advanced by `++` or `+= CONSTANT`, never assigned in the
//! body), or an open loop (`loop`, `while`, `for (;;)`) whose bound is written next to it: a comment
//! on one of the three lines above that starts with `Bounded:` and says why it ends. The driver's
//! own loop guards (naga's `force_loop_bounding`) are then redundant, and a new loop without a
//! bound fails here rather than hanging a card.

use std::path::{Path, PathBuf};

/// One loop that breaks the rule: file, 1-based line, and why.
#[derive(Debug, PartialEq)]
struct Finding {
    line: usize,
    why: String,
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// The text of `line` without a `//` comment.
fn code(line: &str) -> &str {
    line.split("//").next().unwrap_or("")
}

/// Whether `word` occurs in `s` as a whole identifier.
fn has_word(s: &str, word: &str) -> bool {
    s.match_indices(word).any(|(i, _)| {
        let before = s[..i].chars().next_back().is_none_or(|c| !is_ident(c));
        let after = s[i + word.len()..]
            .chars()
            .next()
            .is_none_or(|c| !is_ident(c));
        before && after
    })
}

/// Whether `s` writes `name` (`name =`, `name +=`, `name++`, `++name`, …; not `==`).
fn writes(s: &str, name: &str) -> bool {
    let s = s.replace(' ', "");
    let ops = ["++", "--", "+=", "-=", "*=", "/=", "|=", "&=", "<<=", ">>="];
    s.match_indices(name).any(|(i, _)| {
        let before = &s[..i];
        let after = &s[i + name.len()..];
        if before.chars().next_back().is_some_and(is_ident)
            || after.chars().next().is_some_and(is_ident)
        {
            return false;
        }
        let assigned = after.starts_with('=') && !after.starts_with("==");
        assigned
            || ops.iter().any(|op| after.starts_with(op))
            || before.ends_with("++")
            || before.ends_with("--")
    })
}

/// The counter of a counted `for` header `init; cond; step` (the text inside the parentheses), or
/// why the header is not one.
fn counter(header: &str) -> Result<String, String> {
    let parts: Vec<&str> = header.split(';').map(str::trim).collect();
    let [init, cond, step] = parts[..] else {
        return Err(format!("`for ({header})` is not init; condition; step"));
    };
    if init.is_empty() || cond.is_empty() || step.is_empty() {
        return Err(format!("`for ({header})` leaves a part out"));
    }
    // `var i = 0u` (WGSL) or `uint i = 0u` (OpenCL C).
    let decl = init.split('=').next().unwrap_or("").trim();
    let name = decl.rsplit(' ').next().unwrap_or("").trim().to_string();
    let kw = decl.split(' ').next().unwrap_or("");
    if !["var", "uint", "int", "ulong", "long"].contains(&kw) || name.is_empty() || decl == name {
        return Err(format!(
            "`for ({header})`: the counter is not declared in the header"
        ));
    }
    let compared = [format!("{name} <"), format!("{name}<")]
        .iter()
        .any(|p| cond.starts_with(p.as_str()));
    if !compared {
        return Err(format!(
            "`for ({header})`: the condition does not start with `{name} <`"
        ));
    }
    let step = step.replace(' ', "");
    let advances = step == format!("{name}++")
        || step == format!("++{name}")
        || step.strip_prefix(&format!("{name}+=")).is_some_and(|k| {
            !k.is_empty()
                && k.chars()
                    .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_' || c == 'u')
                && k != "0"
                && k != "0u"
        });
    if !advances {
        return Err(format!(
            "`for ({header})`: the step is not `{name}++` or `{name} += CONSTANT`"
        ));
    }
    Ok(name)
}

/// The lines of the body that starts at the first `{` at or after `(line, col)`, up to its
/// matching `}` (comments ignored).
fn body(lines: &[&str], line: usize, col: usize) -> String {
    let mut depth = 0i32;
    let mut started = false;
    let mut out = String::new();
    for (k, l) in lines.iter().enumerate().skip(line) {
        let text = code(l);
        let text = if k == line {
            &text[col.min(text.len())..]
        } else {
            text
        };
        for c in text.chars() {
            if started {
                out.push(c);
            }
            match c {
                '{' => {
                    depth += 1;
                    started = true;
                }
                '}' => {
                    depth -= 1;
                    if started && depth == 0 {
                        return out;
                    }
                }
                _ => {}
            }
        }
        out.push('\n');
    }
    out
}

/// Whether one of the three lines above `line` is a `// Bounded:` comment.
fn documented(lines: &[&str], line: usize) -> bool {
    lines[line.saturating_sub(3)..line]
        .iter()
        .any(|l| l.trim_start().starts_with("// Bounded:"))
}

/// Every loop of a kernel text that breaks the rule.
fn check(text: &str) -> Vec<Finding> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        let c = code(l);
        let mut push = |why: String| out.push(Finding { line: i + 1, why });
        if let Some(at) = c.find("for (").or_else(|| c.find("for(")) {
            if at > 0 && c[..at].chars().next_back().is_some_and(is_ident) {
                continue;
            }
            let open = c[at..].find('(').unwrap() + at;
            let Some(close) = c[open..].find(')').map(|k| k + open) else {
                push("a `for` header split over lines".into());
                continue;
            };
            // A header's own parentheses (`min(a, b)` in a bound) end at the last `)` before `{`.
            let close = c[..c[close..].find('{').map_or(c.len(), |k| k + close)]
                .rfind(')')
                .unwrap_or(close);
            let header = &c[open + 1..close];
            if header.replace(' ', "") == ";;" {
                if !documented(&lines, i) {
                    push("`for (;;)` without a `// Bounded:` comment".into());
                }
                continue;
            }
            match counter(header) {
                Ok(name) => {
                    let b = body(&lines, i, close);
                    if writes(&b, &name) {
                        push(format!("the body of `for ({header})` writes `{name}`"));
                    }
                }
                Err(why) => push(why),
            }
        } else if ((has_word(c, "loop") && c.trim_end().ends_with('{'))
            || (has_word(c, "while") && c.contains("while ("))
            || c.trim_start().starts_with("do {"))
            && !documented(&lines, i)
        {
            push(format!("`{}` without a `// Bounded:` comment", c.trim()));
        }
    }
    out
}

fn kernel_files() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders");
    let mut files = Vec::new();
    for (dir, ext) in [("wgsl", "wgsl"), ("cl", "cl")] {
        for e in std::fs::read_dir(root.join(dir)).expect("shaders directory") {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == ext) {
                files.push(p);
            }
        }
    }
    files.sort();
    files
}

#[test]
fn every_kernel_loop_is_bounded() {
    let files = kernel_files();
    assert!(files.len() >= 20, "found only {} kernel files", files.len());
    let mut loops = 0;
    let mut bad = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        loops += text
            .lines()
            .filter(|l| {
                let c = code(l);
                c.contains("for (")
                    || c.contains("for(")
                    || has_word(c, "loop")
                    || c.contains("while (")
            })
            .count();
        for finding in check(&text) {
            bad.push(format!("{}:{}: {}", f.display(), finding.line, finding.why));
        }
    }
    assert!(
        loops >= 60,
        "only {loops} loops seen: is the scan reading the kernels?"
    );
    assert!(
        bad.is_empty(),
        "unbounded or undocumented loops:\n{}",
        bad.join("\n")
    );
}

#[test]
fn the_check_catches_unbounded_loops() {
    let cases = [
        ("loop {\n    x += 1u;\n}\n", "loop"),
        ("while (bits != 0u) {\n    bits >>= 1u;\n}\n", "while"),
        ("for (;;) {\n}\n", "for (;;)"),
        ("for (var i = 0u; i < n; i++) {\n    i = 0u;\n}\n", "writes"),
        (
            "for (uint i = 0u; i < n; ++i) {\n    if (a) { --i; }\n}\n",
            "writes",
        ),
        ("for (var i = 0u; i < n; i += step) {\n}\n", "step"),
        ("for (var i = 0u; i < n; i += 0u) {\n}\n", "step"),
        ("for (var i = 0u; j < n; i++) {\n}\n", "condition"),
        ("for (i = 0u; i < n; i++) {\n}\n", "declared"),
        ("for (var i = 0u; i < n;) {\n}\n", "part"),
        ("for (var i = 10u; i > 0u; i--) {\n}\n", "condition"),
    ];
    for (text, why) in cases {
        let found = check(text);
        assert_eq!(found.len(), 1, "{text:?}: {found:?}");
        assert!(found[0].why.contains(why), "{text:?}: {found:?}");
    }
    let fine = [
        "// Bounded: the walk returns at frame.max_steps.\nloop {\n}\n",
        "for (var i = 0u; i < min(n, 8u); i++) {\n    let j = i + 1u;\n    if (j == i) { }\n}\n",
        "for (uint w = lid; w < params->occ_words; w += BOX_GROUP) {\n    x[w] = 0u;\n}\n",
        "for (var k = 1u; k <= n; k++) {\n    s += k;\n}\n",
        "// a loop { in a comment\nlet looped = 1u;\n",
    ];
    for text in fine {
        assert_eq!(check(text), [], "{text:?}");
    }
}
