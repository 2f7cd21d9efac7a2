//! Typed access to an element's attributes after default classes have been merged in.

use super::error::MjcfError;
use super::xml::Element;

/// Attributes of one element: its own values over the values of its default class chain.
pub struct Attrs<'a> {
    pub element: &'a Element,
    values: Vec<(String, String)>,
}

impl<'a> Attrs<'a> {
    /// `defaults` are applied first (outermost class first), then the element's own attributes.
    pub fn resolve(element: &'a Element, defaults: &[&[(String, String)]]) -> Self {
        let mut values: Vec<(String, String)> = Vec::new();
        for layer in defaults
            .iter()
            .copied()
            .chain(std::iter::once(element.attrs.as_slice()))
        {
            for (k, v) in layer {
                match values.iter_mut().find(|(kk, _)| kk == k) {
                    Some(slot) => slot.1 = v.clone(),
                    None => values.push((k.clone(), v.clone())),
                }
            }
        }
        Attrs { element, values }
    }

    pub fn error(&self, attribute: &str, message: impl Into<String>) -> MjcfError {
        self.element.error(Some(attribute), message)
    }

    pub fn str(&self, key: &str) -> Option<&str> {
        self.values
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// All numbers of an attribute (any count), each finite.
    pub fn numbers(&self, key: &str) -> Result<Option<Vec<f64>>, MjcfError> {
        let Some(text) = self.str(key) else {
            return Ok(None);
        };
        let mut out = Vec::new();
        for token in text.split_whitespace() {
            let v: f64 = token.parse().map_err(|_| {
                self.error(key, format!("'{token}' is not a number (value \"{text}\")"))
            })?;
            if !v.is_finite() {
                return Err(self.error(key, format!("'{token}' is not a finite number")));
            }
            out.push(v);
        }
        Ok(Some(out))
    }

    /// Exactly `N` numbers.
    pub fn array<const N: usize>(&self, key: &str) -> Result<Option<[f64; N]>, MjcfError> {
        let Some(v) = self.numbers(key)? else {
            return Ok(None);
        };
        if v.len() != N {
            return Err(self.error(key, format!("expected {N} numbers, found {}", v.len())));
        }
        let mut out = [0.0; N];
        out.copy_from_slice(&v);
        Ok(Some(out))
    }

    /// Between 1 and `N` numbers; the missing trailing ones come from `fill`.
    pub fn array_prefix<const N: usize>(
        &self,
        key: &str,
        fill: [f64; N],
    ) -> Result<[f64; N], MjcfError> {
        let Some(v) = self.numbers(key)? else {
            return Ok(fill);
        };
        if v.is_empty() || v.len() > N {
            return Err(self.error(key, format!("expected 1 to {N} numbers, found {}", v.len())));
        }
        let mut out = fill;
        out[..v.len()].copy_from_slice(&v);
        Ok(out)
    }

    pub fn f64(&self, key: &str) -> Result<Option<f64>, MjcfError> {
        Ok(self.array::<1>(key)?.map(|a| a[0]))
    }

    pub fn f64_or(&self, key: &str, default: f64) -> Result<f64, MjcfError> {
        Ok(self.f64(key)?.unwrap_or(default))
    }

    /// A non-negative integer.
    pub fn uint_or(&self, key: &str, default: u32) -> Result<u32, MjcfError> {
        match self.str(key) {
            None => Ok(default),
            Some(t) => t
                .trim()
                .parse::<u32>()
                .map_err(|_| self.error(key, format!("'{t}' is not a non-negative integer"))),
        }
    }

    /// `true`/`false`.
    pub fn bool(&self, key: &str) -> Result<Option<bool>, MjcfError> {
        match self.str(key) {
            None => Ok(None),
            Some("true") => Ok(Some(true)),
            Some("false") => Ok(Some(false)),
            Some(t) => Err(self.error(key, format!("'{t}' is not true or false"))),
        }
    }

    /// `true`/`false`/`auto` as MuJoCo resolves them: `auto` (or absent) means "limited iff a
    /// range other than `0 0` is given"; without `autolimits` such a range with `auto` is an
    /// error (MuJoCo's `checklimited`), and no range means not limited.
    pub fn limited(&self, key: &str, range_key: &str, autolimits: bool) -> Result<bool, MjcfError> {
        match self.str(key) {
            Some("true") => Ok(true),
            Some("false") => Ok(false),
            None | Some("auto") => {
                let has_range = self
                    .numbers(range_key)?
                    .is_some_and(|r| r.iter().any(|v| *v != 0.0));
                if has_range && !autolimits {
                    return Err(self.error(
                        range_key,
                        format!(
                            "'{range_key}' is given without '{key}' while compiler autolimits is \
                             false: give '{key}' explicitly or set autolimits=\"true\""
                        ),
                    ));
                }
                Ok(has_range)
            }
            Some(t) => Err(self.error(key, format!("'{t}' is not true, false or auto"))),
        }
    }

    /// One of `choices`.
    pub fn keyword<'c>(
        &self,
        key: &str,
        choices: &[&'c str],
        default: &'c str,
    ) -> Result<&'c str, MjcfError> {
        match self.str(key) {
            None => Ok(default),
            Some(t) => choices.iter().find(|c| **c == t).copied().ok_or_else(|| {
                self.error(key, format!("'{t}' is not one of {}", choices.join(", ")))
            }),
        }
    }
}
