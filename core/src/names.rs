//! Enum values by name: one spelling per value, written once with [`named_enum!`](crate::named_enum),
//! for flags (nodes/common turns [`Named`] into a clap parser), launch files, results and logs.

/// An enum whose values have names.
pub trait Named: Sized + Copy + 'static {
    /// Every value, in declaration order.
    const ALL: &'static [Self];
    /// The value's name.
    fn name(self) -> &'static str;
    /// Other names it is also known by.
    fn aliases(self) -> &'static [&'static str];
    /// The value named (or aliased) `s`.
    fn from_name(s: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|v| v.name() == s || v.aliases().contains(&s))
    }
}

/// Names every value of an enum: `name()`, [`Named`], `FromStr` (an unknown name is
/// `CoreError::UnknownName` for `field`) and `Display`, from one table
/// `Variant => "name" | "alias", …`.
#[macro_export]
macro_rules! named_enum {
    ($ty:ty, $field:literal { $($variant:ident => $name:literal $(| $alias:literal)*),+ $(,)? }) => {
        impl $ty {
            /// The value's name (flags, launch files, results).
            pub fn name(self) -> &'static str {
                match self { $(Self::$variant => $name),+ }
            }
        }
        impl $crate::names::Named for $ty {
            const ALL: &'static [Self] = &[$(Self::$variant),+];
            fn name(self) -> &'static str {
                <$ty>::name(self)
            }
            fn aliases(self) -> &'static [&'static str] {
                match self { $(Self::$variant => &[$($alias),*]),+ }
            }
        }
        impl std::str::FromStr for $ty {
            type Err = $crate::CoreError;
            fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
                <Self as $crate::names::Named>::from_name(s).ok_or_else(|| $crate::CoreError::UnknownName {
                    field: $field,
                    value: s.to_string(),
                    expected: concat!($($name, " "),+),
                })
            }
        }
        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}
