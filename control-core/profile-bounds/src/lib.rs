//! The range of every number a profile section holds. Each crate that owns
//! a section's type states its fields' ranges beside it ([`Bounded`]),
//! keyed relative to the section; the profile composes the sections under
//! their keys and refuses every value outside its range before anything is
//! built. No dependencies: every crate with a section can use it.

/// The range of one number (`key` relative to its section, dotted for a
/// nested field; an array's bound holds for each element).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bound {
    pub key: &'static str,
    pub min: f64,
    pub max: f64,
    /// The value that switches this protective limit off, and what is then off.
    pub off: Option<(f64, &'static str)>,
}

impl Bound {
    pub const fn new(key: &'static str, min: f64, max: f64) -> Self {
        Self { key, min, max, off: None }
    }

    /// A protective limit that `value` switches off (reported as a warning).
    pub const fn or_off(self, value: f64, what: &'static str) -> Self {
        Self { off: Some((value, what)), ..self }
    }
}

/// A profile section whose numbers have ranges: an entry per number it
/// holds itself (its nested sections state their own), and the longest
/// each array may be.
pub trait Bounded {
    const BOUNDS: &'static [Bound];
    /// Arrays (`key`, most elements).
    const LENGTHS: &'static [(&'static str, usize)] = &[];
}
