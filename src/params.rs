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

/// Sets one field of a parameter tree from text (`key` dotted, e.g. `car.max_age`): the value
/// is read as the JSON type of the field's current value and the whole struct checked again.
/// The error names the key: unknown (with the `known` keys), unparsable, or out of range.
#[cfg(feature = "engine")]
pub fn set_field<T: serde::Serialize + serde::de::DeserializeOwned>(
    current: &T,
    key: &str,
    value: &str,
    known: impl FnOnce() -> Vec<String>,
) -> crate::Result<T> {
    use crate::Error;
    let mut tree = serde_json::to_value(current).expect("parameters serialise");
    let slot = key
        .split('.')
        .try_fold(&mut tree, |v, k| v.get_mut(k))
        .filter(|v| !v.is_object());
    let Some(slot) = slot else {
        return Err(Error::invalid(
            "set",
            format!("unknown parameter {key:?}; known: {}", known().join(", ")),
        ));
    };
    let parsed = match slot {
        serde_json::Value::Bool(_) => value.parse::<bool>().ok().map(serde_json::Value::Bool),
        _ => serde_json::from_str::<serde_json::Value>(value)
            .ok()
            .filter(|v| v.is_number()),
    };
    *slot = parsed.ok_or_else(|| Error::invalid(key, format!("cannot parse {value:?}")))?;
    serde_path_to_error::deserialize(tree)
        .map_err(|e| Error::invalid(e.path().to_string(), e.inner().to_string()))
}

/// `NAME=VALUE` settings split, each named in the error when it is not.
pub fn split_setting(s: &str) -> crate::Result<(&str, &str)> {
    s.split_once('=')
        .map(|(k, v)| (k.trim(), v.trim()))
        .ok_or_else(|| crate::Error::invalid("set", format!("{s:?} is not NAME=VALUE")))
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
