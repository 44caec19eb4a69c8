//! Tunable parameters, declared once: `params!` writes the struct (serde, unknown fields
//! refused), its `Default` and its documentation table from one list of
//! `/// doc` + `pub name: type = default` entries. `pipeline::Config` builds `--set`, `--set help`
//! and the README's parameter table from them, so nothing is written twice.

/// The documentation of a parameter struct's fields, in declaration order: (name, doc).
pub trait Documented {
    const DOCS: &'static [(&'static str, &'static str)];
}

/// Declares a parameter struct; see the module docs.
#[macro_export]
macro_rules! params {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $(
                $(#[doc = $doc:literal])*
                pub $field:ident : $ty:ty = $default:expr
            ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct $name {
            $( $(#[doc = $doc])* pub $field: $ty, )*
        }

        impl Default for $name {
            fn default() -> Self {
                $name { $( $field: $default, )* }
            }
        }

        impl $crate::params::Documented for $name {
            const DOCS: &'static [(&'static str, &'static str)] = &[
                $( (stringify!($field), concat!($($doc, "\n",)* "")) ),*
            ];
        }
    };
}

/// A doc comment as one line of text.
pub fn one_line(doc: &str) -> String {
    doc.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    crate::params! {
        /// A test struct.
        pub struct Sample {
            /// First line
            /// second line.
            pub a_m: f32 = 1.5,
            pub n: usize = 3,
        }
    }

    #[test]
    fn one_declaration_gives_struct_default_and_docs() {
        let s = Sample::default();
        assert_eq!((s.a_m, s.n), (1.5, 3));
        assert_eq!(Sample::DOCS.len(), 2);
        assert_eq!(Sample::DOCS[0].0, "a_m");
        assert_eq!(one_line(Sample::DOCS[0].1), "First line second line.");
        assert_eq!(Sample::DOCS[1], ("n", ""));
        // Unknown fields are refused; missing ones take their default.
        assert!(serde_json::from_str::<Sample>(r#"{"b": 1}"#).is_err());
        let t: Sample = serde_json::from_str(r#"{"n": 7}"#).unwrap();
        assert_eq!((t.a_m, t.n), (1.5, 7));
    }
}
