//! autotelic: object-centred autotelic agents in a deterministic manipulation world, with
//! bit-exact traces and a replay-and-analysis toolkit. See ARCHITECTURE.md for the map.

// The stages of the data flow, each using only the stages above it (ARCHITECTURE.md):
pub mod analysis; // 4. replay, failure taxonomy, comparison, diagnosis, statistics
pub mod app;
pub mod learn; // 3. networks, SAC, training
pub mod output; // 5. summary, tables, charts, documents, rerun scenes
pub mod sim; // 1. the world, goals, the scripted builder, random streams
pub mod trace; // 2. the trace format and recording an episode (rollout) // 6. the commands as library functions, and their exit codes

/// Lower-case hex of `bytes`, two digits each, with `separator` between bytes (a hash: "";
/// bytes quoted in a message: " ").
pub fn hex(bytes: &[u8], separator: &str) -> String {
    let digits: Vec<String> = bytes.iter().map(|b| format!("{b:02x}")).collect();
    digits.join(separator)
}

/// A name that no variant of an enum has.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} '{given}' ({known})")]
pub struct UnknownName {
    /// What was being named: `strategy`, `architecture`, ...
    pub what: &'static str,
    pub given: String,
    /// The names there are, comma-separated.
    pub known: String,
}

/// One name per variant of an enum, and the conventions that follow from it everywhere (the
/// configs, the command line, the traces and the reports): `name()`, `from_name()`,
/// `Display` (the name), `FromStr` (the name exactly, or in any ASCII case with `any_case`),
/// and serde (written as the name, read through `FromStr`). The error of `FromStr` is
/// [`UnknownName`] unless the invocation gives its own, as `error: Type = |s| expression`.
#[macro_export]
macro_rules! named_enum {
    ($ty:ident, $what:literal, { $($variant:ident => $text:literal),+ $(,)? } $(, $any_case:ident)?) => {
        $crate::named_enum!(@impl $ty, $what, { $($variant => $text),+ },
            error: $crate::UnknownName = |s| $crate::UnknownName {
                what: $what,
                given: s.to_string(),
                known: [$($text),+].join(", "),
            }, any_case: $crate::named_enum!(@case $($any_case)?));
    };
    ($ty:ident, $what:literal, { $($variant:ident => $text:literal),+ $(,)? },
     error: $err:ty = |$s:ident| $make:expr) => {
        $crate::named_enum!(@impl $ty, $what, { $($variant => $text),+ },
            error: $err = |$s| $make, any_case: false);
    };
    (@case any_case) => { true };
    (@case) => { false };
    (@impl $ty:ident, $what:literal, { $($variant:ident => $text:literal),+ },
     error: $err:ty = |$s:ident| $make:expr, any_case: $any:expr) => {
        impl $ty {
            /// The variant's one name.
            pub fn name(&self) -> &'static str {
                match self {
                    $($ty::$variant => $text,)+
                }
            }

            /// The variant of this exact name.
            pub fn from_name(name: &str) -> Option<$ty> {
                [$($ty::$variant),+].into_iter().find(|v| v.name() == name)
            }
        }

        impl ::std::fmt::Display for $ty {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl ::std::str::FromStr for $ty {
            type Err = $err;
            fn from_str($s: &str) -> Result<$ty, $err> {
                $ty::from_name($s)
                    .or_else(|| {
                        let mut variants = [$($ty::$variant),+].into_iter();
                        variants.find(|v| $any && v.name().eq_ignore_ascii_case($s))
                    })
                    .ok_or_else(|| $make)
            }
        }

        impl ::serde::Serialize for $ty {
            fn serialize<S: ::serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }

        impl<'de> ::serde::Deserialize<'de> for $ty {
            fn deserialize<D: ::serde::Deserializer<'de>>(d: D) -> Result<$ty, D::Error> {
                let name = <::std::borrow::Cow<'de, str> as ::serde::Deserialize>::deserialize(d)?;
                name.parse().map_err(::serde::de::Error::custom)
            }
        }
    };
}
