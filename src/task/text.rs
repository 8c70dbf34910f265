//! The task text form: sub-tasks separated by `;` or new lines.
//!
//! ```text
//! task     := subtask ( (";" | newline) subtask )*   empty sub-tasks only at a line's end
//! subtask  := "walk" "to" ["the"] target
//!           | "sit" ["down"] "on" ["the"] object
//!           | "lie" ["down"] "on" ["the"] object
//!           | "stand" "up"
//!           | "get" "up"
//! target   := "user" | "me" | number [","] number | object
//! object   := a name: a letter or "_", then letters, digits, "_", "-", "."
//! ```
//!
//! Keywords are case-insensitive; object names keep their case. `#` starts a comment that
//! runs to the end of the line. `stand up` is for sitting, `get up` for lying. Errors give
//! the 1-based line and character column and say what was expected.

use std::path::{Path, PathBuf};

use super::subtask::{SubTask, Target};

/// A parse error: where (1-based line and character column), what was expected, what was found.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}, column {column}: expected {expected}, found {found}")]
pub struct TaskParseError {
    /// 1-based line.
    pub line: usize,
    /// 1-based character (not byte) column.
    pub column: usize,
    /// What the parser wanted there.
    pub expected: &'static str,
    /// What it found (a quoted word, "end of sub-task" or "end of input").
    pub found: String,
}

/// An error reading a task file.
#[derive(Debug, thiserror::Error)]
pub enum TaskFileError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file's text is not a valid task.
    #[error("{}: {source}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// Where and why.
        source: TaskParseError,
    },
}

/// A word of one sub-task and its 1-based column.
#[derive(Debug, Clone, Copy)]
struct Token<'a> {
    text: &'a str,
    column: usize,
}

/// The words of one sub-task, with the column just past its end.
struct Words<'a> {
    tokens: Vec<Token<'a>>,
    pos: usize,
    line: usize,
    end_column: usize,
}

const VERBS: &str = "a verb (walk, sit, lie, stand, get)";
const TARGET: &str = "a target (an object name, 'user', or 'x y' metres)";
const OBJECT: &str = "an object name";
const NUMBER: &str = "a number";
const Y: &str = "the y coordinate";
const END: &str = "';' or the end of the line";

impl<'a> Words<'a> {
    fn peek(&self) -> Option<Token<'a>> {
        self.tokens.get(self.pos).copied()
    }

    fn next(&mut self) -> Option<Token<'a>> {
        let t = self.peek();
        self.pos += usize::from(t.is_some());
        t
    }

    fn error(&self, tok: Option<Token<'_>>, expected: &'static str) -> TaskParseError {
        match tok {
            Some(t) => TaskParseError {
                line: self.line,
                column: t.column,
                expected,
                found: format!("'{}'", t.text),
            },
            None => TaskParseError {
                line: self.line,
                column: self.end_column,
                expected,
                found: "end of sub-task".into(),
            },
        }
    }

    /// Consumes `word` (case-insensitive) or fails expecting `expected`.
    fn expect(&mut self, word: &str, expected: &'static str) -> Result<(), TaskParseError> {
        match self.next() {
            Some(t) if t.text.eq_ignore_ascii_case(word) => Ok(()),
            other => Err(self.error(other, expected)),
        }
    }

    /// Consumes `word` if it comes next.
    fn optional(&mut self, word: &str) -> bool {
        let hit = self
            .peek()
            .is_some_and(|t| t.text.eq_ignore_ascii_case(word));
        self.pos += usize::from(hit);
        hit
    }

    fn number(&mut self, expected: &'static str) -> Result<f32, TaskParseError> {
        let tok = self.next();
        match tok.map(|t| t.text.parse::<f32>()) {
            Some(Ok(v)) if v.is_finite() => Ok(v),
            Some(_) => Err(self.error(tok, NUMBER)),
            None => Err(self.error(None, expected)),
        }
    }

    fn object(&mut self) -> Result<String, TaskParseError> {
        let tok = self.next();
        match tok {
            Some(t) if is_name(t.text) && !is_user(t.text) => Ok(t.text.to_owned()),
            _ => Err(self.error(tok, OBJECT)),
        }
    }

    fn target(&mut self) -> Result<Target, TaskParseError> {
        self.optional("the");
        let Some(tok) = self.peek() else {
            return Err(self.error(None, TARGET));
        };
        if is_user(tok.text) {
            self.pos += 1;
            Ok(Target::User)
        } else if tok
            .text
            .starts_with(|c: char| c.is_ascii_digit() || "+-.".contains(c))
        {
            let x = self.number(NUMBER)?;
            self.optional(",");
            let y = self.number(Y)?;
            Ok(Target::Point(x, y))
        } else if is_name(tok.text) {
            self.pos += 1;
            Ok(Target::Object(tok.text.to_owned()))
        } else {
            Err(self.error(Some(tok), TARGET))
        }
    }

    fn sub_task(&mut self) -> Result<SubTask, TaskParseError> {
        let verb = self.next();
        let word = verb.map(|t| t.text.to_ascii_lowercase());
        let task = match word.as_deref() {
            Some("walk") => {
                self.expect("to", "'to' after 'walk'")?;
                SubTask::walk_to(self.target()?)
            }
            Some(v @ ("sit" | "lie")) => {
                self.optional("down");
                let on = if v == "sit" {
                    "'on' after 'sit'"
                } else {
                    "'on' after 'lie'"
                };
                self.expect("on", on)?;
                self.optional("the");
                let name = self.object()?;
                if v == "sit" {
                    SubTask::sit_on(name)
                } else {
                    SubTask::lie_on(name)
                }
            }
            Some("stand") => {
                self.expect("up", "'up' after 'stand'")?;
                SubTask::stand_up()
            }
            Some("get") => {
                self.expect("up", "'up' after 'get'")?;
                SubTask::get_up()
            }
            _ => return Err(self.error(verb, VERBS)),
        };
        match self.next() {
            None => Ok(task),
            extra => Err(self.error(extra, END)),
        }
    }
}

fn is_user(word: &str) -> bool {
    word.eq_ignore_ascii_case("user") || word.eq_ignore_ascii_case("me")
}

fn is_name(word: &str) -> bool {
    let mut chars = word.chars();
    chars.next().is_some_and(|c| c.is_alphabetic() || c == '_')
        && chars.all(|c| c.is_alphanumeric() || "_-.".contains(c))
}

/// Splits one line's sub-task text into words (`,` is a word of its own).
fn tokenize(seg: &str, first_column: usize) -> (Vec<Token<'_>>, usize) {
    let mut tokens = Vec::new();
    let mut start: Option<(usize, usize)> = None; // (byte, column)
    let mut column = first_column;
    for (b, c) in seg.char_indices() {
        let sep = c.is_whitespace() || c == ',';
        if sep {
            if let Some((sb, sc)) = start.take() {
                tokens.push(Token {
                    text: &seg[sb..b],
                    column: sc,
                });
            }
            if c == ',' {
                tokens.push(Token { text: ",", column });
            }
        } else if start.is_none() {
            start = Some((b, column));
        }
        column += 1;
    }
    if let Some((sb, sc)) = start {
        tokens.push(Token {
            text: &seg[sb..],
            column: sc,
        });
    }
    (tokens, column)
}

/// Parses the text form into sub-tasks, in order.
///
/// # Errors
/// [`TaskParseError`] at the first problem: no sub-task at all, an empty sub-task followed by
/// another on its line (`a;;b`, `;a`), an unknown verb, a missing or malformed target, extra words.
pub fn parse_task(text: &str) -> Result<Vec<SubTask>, TaskParseError> {
    let mut tasks = Vec::new();
    // An empty sub-task (`;;`) is only fine if nothing follows it on its line.
    let mut pending_empty: Option<(usize, usize)>;
    let mut last_line = 1;
    let mut last_column = 1;
    for (li, raw) in text.lines().enumerate() {
        let line = li + 1;
        let code = raw.split('#').next().unwrap_or("");
        let mut column = 1;
        pending_empty = None;
        let segments: Vec<&str> = code.split(';').collect();
        let n_seg = segments.len();
        for (si, seg) in segments.into_iter().enumerate() {
            let (tokens, end_column) = tokenize(seg, column);
            if tokens.is_empty() {
                // Between two ';' on a line, or before the first: an empty sub-task.
                let explicit = si + 1 < n_seg;
                if explicit && pending_empty.is_none() {
                    pending_empty = Some((line, end_column));
                }
            } else {
                if let Some((l, c)) = pending_empty.take() {
                    return Err(TaskParseError {
                        line: l,
                        column: c,
                        expected: "a sub-task before ';'",
                        found: "';'".into(),
                    });
                }
                let mut words = Words {
                    tokens,
                    pos: 0,
                    line,
                    end_column,
                };
                tasks.push(words.sub_task()?);
            }
            column = end_column + 1; // past the ';'
        }
        last_line = line;
        last_column = raw.chars().count() + 1;
    }
    if tasks.is_empty() {
        return Err(TaskParseError {
            line: last_line,
            column: last_column,
            expected: VERBS,
            found: "end of input".into(),
        });
    }
    Ok(tasks)
}

/// Reads and parses a task file (see [`parse_task`]).
///
/// # Errors
/// [`TaskFileError`] naming the file, with the line and column of a parse error.
pub fn parse_task_file(path: &Path) -> Result<Vec<SubTask>, TaskFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| TaskFileError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_task(&text).map_err(|source| TaskFileError::Parse {
        path: path.to_owned(),
        source,
    })
}

/// The text form of a task, `"; "`-separated (parses back to the same sub-tasks for object
/// names the parser accepts).
pub fn format_task(tasks: &[SubTask]) -> String {
    tasks
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
mod tests;
