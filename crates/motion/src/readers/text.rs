//! Small helpers shared by the text readers: tokens with line numbers and checked numbers.

use glam::{DQuat, DVec3};

/// A whitespace-separated token and its 1-based line.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Token<'a> {
    pub text: &'a str,
    pub line: usize,
}

/// Whitespace tokens over a slice of lines (from `str::lines`, so `\r\n` is handled).
pub(crate) struct TokenStream<'a> {
    lines: &'a [&'a str],
    /// Index of the line `rest` comes from.
    index: usize,
    rest: std::str::SplitWhitespace<'a>,
}

impl<'a> TokenStream<'a> {
    pub fn new(lines: &'a [&'a str]) -> Self {
        let rest = lines.first().copied().unwrap_or("").split_whitespace();
        TokenStream {
            lines,
            index: 0,
            rest,
        }
    }

    /// The next token, or `None` at the end of the text.
    pub fn next_token(&mut self) -> Option<Token<'a>> {
        loop {
            if let Some(text) = self.rest.next() {
                return Some(Token {
                    text,
                    line: self.index + 1,
                });
            }
            self.index += 1;
            let line = self.lines.get(self.index)?;
            self.rest = line.split_whitespace();
        }
    }

    /// The rest of the line of the last token returned, from its next token on, trailing
    /// whitespace removed (for names that may contain spaces); `None` if the line has no token
    /// left.
    pub fn rest_of_line(&mut self) -> Option<Token<'a>> {
        let line = self.lines.get(self.index)?;
        let first = self.rest.next()?;
        let start = first.as_ptr() as usize - line.as_ptr() as usize;
        for _ in self.rest.by_ref() {}
        Some(Token {
            text: line[start..].trim_end(),
            line: self.index + 1,
        })
    }

    /// Index (0-based) of the first line after the line of the last token returned.
    pub fn next_line_index(&self) -> usize {
        self.index + 1
    }

    /// 1-based number of the last line (for "unexpected end of file" errors).
    pub fn last_line(&self) -> usize {
        self.lines.len().max(1)
    }
}

/// Parses a finite f64 (`inf` and `NaN` are rejected).
pub(crate) fn parse_f64(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("non-finite number '{}'", clip(text))),
        Err(_) => Err(format!("expected a number, found '{}'", clip(text))),
    }
}

/// `v` when `|v| <= max`, else a message naming it as `what`.
pub(crate) fn check_range(v: f64, max: f64, what: &str) -> Result<f64, String> {
    if v.abs() <= max {
        Ok(v)
    } else {
        Err(format!("{what} {} is beyond ±{max}", show(v)))
    }
}

/// A number for a message: plain when moderate, else in exponent form (`1e308`, not 309
/// digits).
pub(crate) fn show(v: f64) -> String {
    if v == 0.0 || (1e-4..1e9).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// Parses a non-negative integer count.
pub(crate) fn parse_count(text: &str) -> Result<usize, String> {
    text.parse::<usize>()
        .map_err(|_| format!("expected a non-negative integer, found '{}'", clip(text)))
}

/// Shortens a token for an error message (fuzzed input can hold huge tokens).
pub(crate) fn clip(text: &str) -> String {
    const MAX: usize = 40;
    if text.chars().count() <= MAX {
        text.to_string()
    } else {
        let head: String = text.chars().take(MAX).collect();
        format!("{head}…")
    }
}

/// A rotation axis of an Euler channel or dof.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// The x axis.
    X,
    /// The y axis.
    Y,
    /// The z axis.
    Z,
}

impl Axis {
    /// Axis from a letter, `x`/`X`, `y`/`Y` or `z`/`Z`.
    pub fn from_letter(c: char) -> Option<Axis> {
        match c.to_ascii_lowercase() {
            'x' => Some(Axis::X),
            'y' => Some(Axis::Y),
            'z' => Some(Axis::Z),
            _ => None,
        }
    }

    /// The unit vector of the axis.
    pub fn unit(self) -> DVec3 {
        match self {
            Axis::X => DVec3::X,
            Axis::Y => DVec3::Y,
            Axis::Z => DVec3::Z,
        }
    }

    /// Component `self` of `v`.
    pub fn component(self, v: DVec3) -> f64 {
        match self {
            Axis::X => v.x,
            Axis::Y => v.y,
            Axis::Z => v.z,
        }
    }

    /// Rotation by `radians` about this axis.
    pub fn rotation(self, radians: f64) -> DQuat {
        match self {
            Axis::X => DQuat::from_rotation_x(radians),
            Axis::Y => DQuat::from_rotation_y(radians),
            Axis::Z => DQuat::from_rotation_z(radians),
        }
    }
}

/// Parses a 3-letter axis order such as `XYZ` (each axis once).
pub(crate) fn parse_axis_order(text: &str) -> Result<[Axis; 3], String> {
    let letters: Vec<Option<Axis>> = text.chars().map(Axis::from_letter).collect();
    let bad = || format!("expected an axis order like XYZ, found '{}'", clip(text));
    if letters.len() != 3 {
        return Err(bad());
    }
    let mut order = [Axis::X; 3];
    for (slot, a) in order.iter_mut().zip(&letters) {
        *slot = a.ok_or_else(bad)?;
    }
    if order[0] == order[1] || order[1] == order[2] || order[0] == order[2] {
        return Err(bad());
    }
    Ok(order)
}
