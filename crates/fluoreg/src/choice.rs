//! Closed choices with one text form each.
//!
//! Every closed choice of the tool (optimiser, MRF solver and update rule, renderer, protocol,
//! volume values, ...) is an enum declared with [`crate::closed_choice!`]: one kebab-case name per
//! variant, used by `FromStr`, `Display`, serde (case files, result files, run records) and the
//! command line alike, so that a name is spelled once and a bad one gets the same message
//! everywhere: `invalid FIELD: expected one of a, b or c, got "x"`.

/// `a, b or c`: the names of a closed choice, for messages.
pub fn one_of(names: &[&str]) -> String {
    match names {
        [] => String::new(),
        [one] => (*one).to_string(),
        [init @ .., last] => format!("one of {} or {last}", init.join(", ")),
    }
}

/// Declares a closed choice: an enum of unit variants, each with its kebab-case name, with
/// `ALL`, `name()`, `Display`, `FromStr` (errors name `$field`) and serde as that name.
#[macro_export]
macro_rules! closed_choice {
    (
        $(#[$meta:meta])*
        pub enum $name:ident as $field:literal {
            $( $(#[$vmeta:meta])* $variant:ident = $text:literal, )+
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
        pub enum $name {
            $( $(#[$vmeta])* $variant, )+
        }

        impl $name {
            /// Every choice, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The choice's one text form (kebab-case).
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }

            /// Every name, in declaration order.
            pub fn names() -> Vec<&'static str> {
                Self::ALL.iter().map(|c| c.name()).collect()
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl std::str::FromStr for $name {
            type Err = $crate::Error;

            fn from_str(text: &str) -> Result<Self, $crate::Error> {
                Self::ALL
                    .iter()
                    .copied()
                    .find(|c| c.name() == text.trim())
                    .ok_or_else(|| {
                        $crate::Error::invalid($field, $crate::__one_of(&Self::names()), text)
                    })
            }
        }

        impl serde::Serialize for $name {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }

        impl<'de> serde::Deserialize<'de> for $name {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let text = <String as serde::Deserialize>::deserialize(d)?;
                text.parse().map_err(serde::de::Error::custom)
            }
        }
    };
}

/// Serde through `Display` / `FromStr`, for choices with parameters (the metric's text form).
pub mod as_text {
    use std::fmt::Display;
    use std::str::FromStr;

    /// Serialise as the value's text form.
    pub fn serialize<T: Display, S: serde::Serializer>(value: &T, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(value)
    }

    /// Deserialise from a text form, with the parser's message.
    pub fn deserialize<'de, T, D>(d: D) -> Result<T, D::Error>
    where
        T: FromStr,
        T::Err: Display,
        D: serde::Deserializer<'de>,
    {
        let text = <String as serde::Deserialize>::deserialize(d)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    closed_choice! {
        /// A test choice.
        pub enum Fruit as "fruit" {
            /// An apple.
            Apple = "apple",
            /// A blood orange.
            BloodOrange = "blood-orange",
        }
    }

    #[test]
    fn names_round_trip_and_a_bad_one_lists_the_choices() {
        for f in Fruit::ALL {
            assert_eq!(f.to_string().parse::<Fruit>().unwrap(), *f);
        }
        let e = "pear".parse::<Fruit>().unwrap_err().to_string();
        assert_eq!(
            e,
            "invalid fruit: expected one of apple or blood-orange, got \"pear\""
        );
        assert_eq!(one_of(&["a", "b", "c"]), "one of a, b or c");
        let json = serde_json::to_string(&Fruit::BloodOrange).unwrap();
        assert_eq!(json, "\"blood-orange\"");
        assert_eq!(
            serde_json::from_str::<Fruit>(&json).unwrap(),
            Fruit::BloodOrange
        );
        assert!(serde_json::from_str::<Fruit>("\"kiwi\"")
            .unwrap_err()
            .to_string()
            .contains("apple or blood-orange"));
    }
}
