//! Rust source read by syntax, as far as the shape test needs: tokens (comments, strings, raw
//! strings, chars and lifetimes told apart), bracket groups, and items with their attributes,
//! so that a `#[cfg(test)]` item is skipped whole and every other line is seen.
//!
//! Hand-written rather than `syn`: `syn` is a build dependency here (proc macros, compiled with
//! the release profile's build-override), and as a dependency of a test it would compile a
//! second time at the release profile, which the one-build rule forbids (docs/build.md).

/// One token: an identifier or keyword, a punctuation character, or a literal.
#[derive(Debug, Clone, PartialEq)]
pub enum Tok {
    /// An identifier or keyword (raw identifiers without their `r#`).
    Ident(String),
    /// One punctuation character, brackets included.
    Punct(char),
    /// A string, char, byte or number literal.
    Literal,
}

/// A token and the 1-based line it starts on.
#[derive(Debug, Clone)]
pub struct Token {
    /// What it is.
    pub tok: Tok,
    /// Its line.
    pub line: usize,
}

/// The tokens of `text`, comments dropped.
pub fn tokens(text: &str) -> Vec<Token> {
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let (mut i, mut line) = (0, 1);
    let newlines = |from: usize, to: usize, chars: &[char]| chars[from..to].iter().filter(|c| **c == '\n').count();
    while i < chars.len() {
        let c = chars[i];
        let next = chars.get(i + 1).copied();
        let start = i;
        let start_line = line;
        if c == '\n' {
            line += 1;
            i += 1;
            continue;
        }
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        if c == '/' && next == Some('/') {
            while i < chars.len() && chars[i] != '\n' {
                i += 1;
            }
            continue;
        }
        if c == '/' && next == Some('*') {
            let mut depth = 0;
            while i < chars.len() {
                if chars[i] == '/' && chars.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if chars[i] == '*' && chars.get(i + 1) == Some(&'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
            line += newlines(start, i.min(chars.len()), &chars);
            continue;
        }
        // Raw strings: r"…", r#"…"#, br#"…"#, cr"…".
        let raw_at = match (c, next) {
            ('r', Some('"' | '#')) => Some(i + 1),
            ('b' | 'c', Some('r')) if matches!(chars.get(i + 2), Some('"' | '#')) => Some(i + 2),
            _ => None,
        };
        if let Some(at) = raw_at {
            let hashes = chars[at..].iter().take_while(|c| **c == '#').count();
            if chars.get(at + hashes) == Some(&'"') {
                let mut j = at + hashes + 1;
                loop {
                    if j >= chars.len() {
                        break;
                    }
                    if chars[j] == '"' && chars[j + 1..].iter().take(hashes).filter(|c| **c == '#').count() == hashes {
                        j += 1 + hashes;
                        break;
                    }
                    j += 1;
                }
                line += newlines(start, j.min(chars.len()), &chars);
                i = j;
                out.push(Token { tok: Tok::Literal, line: start_line });
                continue;
            }
            if c == 'r' && next == Some('#') {
                // A raw identifier, r#name.
                let mut j = i + 2;
                while j < chars.len() && (chars[j].is_alphanumeric() || chars[j] == '_') {
                    j += 1;
                }
                out.push(Token { tok: Tok::Ident(chars[i + 2..j].iter().collect()), line });
                i = j;
                continue;
            }
        }
        if c == '"' || ((c == 'b' || c == 'c') && next == Some('"')) {
            let mut j = if c == '"' { i + 1 } else { i + 2 };
            while j < chars.len() && chars[j] != '"' {
                j += if chars[j] == '\\' { 2 } else { 1 };
            }
            line += newlines(start, (j + 1).min(chars.len()), &chars);
            i = j + 1;
            out.push(Token { tok: Tok::Literal, line: start_line });
            continue;
        }
        if c == '\'' || (c == 'b' && next == Some('\'')) {
            let q = if c == 'b' { i + 1 } else { i };
            let after = chars.get(q + 1).copied();
            let is_char = after == Some('\\') || chars.get(q + 2) == Some(&'\'');
            if is_char {
                let mut j = q + 1;
                while j < chars.len() && chars[j] != '\'' {
                    j += if chars[j] == '\\' { 2 } else { 1 };
                }
                i = j + 1;
                out.push(Token { tok: Tok::Literal, line });
            } else {
                // A lifetime or label: the quote, then its name as an identifier.
                out.push(Token { tok: Tok::Punct('\''), line });
                i = q + 1;
            }
            continue;
        }
        if c.is_alphabetic() || c == '_' {
            let mut j = i;
            while j < chars.len() && (chars[j].is_alphanumeric() || chars[j] == '_') {
                j += 1;
            }
            out.push(Token { tok: Tok::Ident(chars[i..j].iter().collect()), line });
            i = j;
            continue;
        }
        if c.is_ascii_digit() {
            let mut j = i;
            while j < chars.len() && (chars[j].is_alphanumeric() || chars[j] == '_' || chars[j] == '.') {
                // `0..n` and `x.0.max()`: a dot is part of the number only before a digit.
                if chars[j] == '.' && !chars.get(j + 1).is_some_and(|d| d.is_ascii_digit()) {
                    break;
                }
                j += 1;
            }
            out.push(Token { tok: Tok::Literal, line });
            i = j;
            continue;
        }
        out.push(Token { tok: Tok::Punct(c), line });
        i += 1;
    }
    out
}

/// For each opening bracket's index, the index of its closing one (others: itself).
fn matching(tokens: &[Token]) -> Vec<usize> {
    let mut close: Vec<usize> = (0..tokens.len()).collect();
    let mut stack = Vec::new();
    for (i, t) in tokens.iter().enumerate() {
        match t.tok {
            Tok::Punct('(' | '[' | '{') => stack.push(i),
            Tok::Punct(')' | ']' | '}') => {
                if let Some(open) = stack.pop() {
                    close[open] = i;
                }
            }
            _ => {}
        }
    }
    close
}

/// What the shape test sees of one source file.
#[derive(Debug, Default)]
pub struct SourceShape {
    /// Every function outside `#[cfg(test)]` items: its first line, its length in lines and
    /// its head (`fn name`).
    pub functions: Vec<(usize, usize, String)>,
    /// The 1-based lines inside `#[cfg(test)]` items (attribute included).
    pub test_lines: Vec<(usize, usize)>,
}

impl SourceShape {
    /// Reads `text` by its items.
    pub fn of(text: &str) -> Self {
        let tokens = tokens(text);
        let close = matching(&tokens);
        let mut shape = Self::default();
        shape.items(&tokens, &close, 0, tokens.len());
        shape
    }

    /// The lines of `text` outside `#[cfg(test)]` items (test lines left empty, so numbers hold).
    pub fn code(&self, text: &str) -> Vec<String> {
        text.lines()
            .enumerate()
            .map(|(i, l)| {
                let n = i + 1;
                if self.test_lines.iter().any(|(a, b)| (*a..=*b).contains(&n)) {
                    String::new()
                } else {
                    l.to_string()
                }
            })
            .collect()
    }

    /// How many lines are outside `#[cfg(test)]` items.
    pub fn code_line_count(&self, text: &str) -> usize {
        let test: usize = self.test_lines.iter().map(|(a, b)| b - a + 1).sum();
        text.lines().count().saturating_sub(test)
    }

    /// The items in tokens[from..to].
    fn items(&mut self, tokens: &[Token], close: &[usize], from: usize, to: usize) {
        let mut i = from;
        while i < to {
            let first = i;
            let mut is_test = false;
            // Attributes: `#[…]` and inner `#![…]`.
            while i < to && tokens[i].tok == Tok::Punct('#') {
                let open = if tokens.get(i + 1).map(|t| &t.tok) == Some(&Tok::Punct('!')) { i + 2 } else { i + 1 };
                if tokens.get(open).map(|t| &t.tok) != Some(&Tok::Punct('[')) {
                    break;
                }
                is_test |= is_cfg_test(&tokens[open + 1..close[open]]);
                i = close[open] + 1;
            }
            if i >= to {
                break;
            }
            let (kind, body, end) = item_extent(tokens, close, i, to);
            if is_test {
                self.test_lines.push((tokens[first].line, tokens[end.min(to - 1)].line));
            } else if let Some(body) = body {
                let name = kind.name.clone();
                match kind.keyword.as_str() {
                    "fn" => {
                        let (a, b) = (tokens[i].line, tokens[close[body]].line);
                        self.functions.push((a, b - a + 1, format!("fn {name}")));
                    }
                    "mod" | "impl" | "trait" => self.items(tokens, close, body + 1, close[body]),
                    _ => {}
                }
            }
            i = end + 1;
        }
    }
}

/// Whether an attribute's tokens are `cfg(…)` that holds only under test (`test`, not `not(test)`).
fn is_cfg_test(attr: &[Token]) -> bool {
    let idents: Vec<&str> = attr
        .iter()
        .filter_map(|t| match &t.tok {
            Tok::Ident(s) => Some(s.as_str()),
            _ => None,
        })
        .collect();
    idents.first() == Some(&"cfg") && idents.contains(&"test") && !idents.contains(&"not")
}

/// An item's keyword (`fn`, `mod`, `impl`, …, `macro` for an invocation) and name.
struct ItemKind {
    keyword: String,
    name: String,
}

const QUALIFIERS: [&str; 5] = ["pub", "unsafe", "async", "default", "extern"];
const BRACED: [&str; 9] = ["fn", "mod", "impl", "trait", "struct", "enum", "union", "macro_rules", "macro"];

/// Where the item starting at `i` ends: its kind, its body's `{` (if it has one) and its last token.
fn item_extent(tokens: &[Token], close: &[usize], i: usize, to: usize) -> (ItemKind, Option<usize>, usize) {
    // The leading qualifiers, then the keyword (`const fn` is a function, `const X` a constant).
    let mut j = i;
    let mut keyword = String::new();
    while j < to {
        match &tokens[j].tok {
            Tok::Ident(s) if QUALIFIERS.contains(&s.as_str()) => j += 1,
            Tok::Ident(s)
                if s == "const"
                    && matches!(tokens.get(j + 1).map(|t| &t.tok), Some(Tok::Ident(n)) if ["fn", "unsafe", "async", "extern"].contains(&n.as_str())) =>
            {
                j += 1
            }
            Tok::Literal => j += 1,                       // extern "C"
            Tok::Punct('(') if j > i => j = close[j] + 1, // pub(crate)
            Tok::Ident(s) => {
                keyword = s.clone();
                break;
            }
            _ => break,
        }
    }
    let is_macro = tokens.get(j + 1).map(|t| &t.tok) == Some(&Tok::Punct('!')) && keyword != "macro_rules";
    if is_macro {
        keyword = "macro".into();
    }
    let name = match tokens.get(j + 1).map(|t| &t.tok) {
        Some(Tok::Ident(n)) => n.clone(),
        _ => String::new(),
    };
    let braced = BRACED.contains(&keyword.as_str());
    let mut k = j;
    while k < to {
        match tokens[k].tok {
            Tok::Punct(';') => return (ItemKind { keyword, name }, None, k),
            // A body ends a braced item (an `extern { … }` block has no keyword of its own).
            Tok::Punct('{') if braced || keyword.is_empty() => return (ItemKind { keyword, name }, Some(k), close[k]),
            Tok::Punct('(' | '[' | '{') => k = close[k] + 1,
            _ => k += 1,
        }
    }
    (ItemKind { keyword, name }, None, to - 1)
}
