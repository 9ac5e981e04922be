//! Typed values of the command line's flags (`--method`, `--precision`), so that `--help` lists
//! the choices and a wrong value is refused by clap with the list.

use clap::builder::PossibleValue;
use clap::ValueEnum;
use terrain_core::{Method, Precision};

/// `--method`: the root refinement inside a cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MethodArg(pub Method);

/// Every method the flag accepts: linear, neubauer (= neubauer-2), neubauer-1..=16, exact.
static METHODS: std::sync::LazyLock<Vec<MethodArg>> = std::sync::LazyLock::new(|| {
    let mut v = vec![MethodArg(Method::Linear)];
    v.extend(
        (1..=Method::MAX_NEUBAUER_ITERATIONS)
            .map(|iterations| MethodArg(Method::Neubauer { iterations })),
    );
    v.push(MethodArg(Method::Exact));
    v
});

/// The flag's names of `Method::Neubauer { iterations: 1..=16 }` (clap wants `'static` names).
const NEUBAUER: [&str; 16] = [
    "neubauer-1",
    "neubauer-2",
    "neubauer-3",
    "neubauer-4",
    "neubauer-5",
    "neubauer-6",
    "neubauer-7",
    "neubauer-8",
    "neubauer-9",
    "neubauer-10",
    "neubauer-11",
    "neubauer-12",
    "neubauer-13",
    "neubauer-14",
    "neubauer-15",
    "neubauer-16",
];

impl ValueEnum for MethodArg {
    fn value_variants<'a>() -> &'a [Self] {
        &METHODS
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let v = PossibleValue::new(match self.0 {
            Method::Linear => "linear",
            Method::Exact => "exact",
            Method::Neubauer { iterations } => NEUBAUER[(iterations as usize).clamp(1, 16) - 1],
        });
        Some(match self.0 {
            Method::Linear => {
                v.help("one linear root between the cell's entry and exit densities (fastest)")
            }
            Method::Neubauer { iterations: 1 } => {
                v.help("one linear refinement of the root (neubauer-N: N of them)")
            }
            Method::Neubauer { iterations: 2 } => v
                .alias("neubauer")
                .help("two refinements: the presets' default (`neubauer` means this too)"),
            Method::Neubauer { iterations } => {
                // neubauer-3 ... neubauer-16 work; the list shows the first two and the last.
                if iterations == Method::MAX_NEUBAUER_ITERATIONS {
                    v.help("the most refinements (any neubauer-N with N in 1..=16 works)")
                } else {
                    v.hide(true)
                }
            }
            Method::Exact => {
                v.help("the cubic's exact first root (Marmitt et al.; finds double crossings)")
            }
        })
    }
}

/// `--precision`: how density samples are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PrecisionArg(pub Precision);

impl ValueEnum for PrecisionArg {
    fn value_variants<'a>() -> &'a [Self] {
        &[
            PrecisionArg(Precision::F32),
            PrecisionArg(Precision::F16),
            PrecisionArg(Precision::U16),
            PrecisionArg(Precision::U8),
        ]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let v = PossibleValue::new(self.0.label());
        Some(match self.0 {
            Precision::F32 => v.help("32-bit float (exact; 4 bytes a sample)"),
            Precision::F16 => v.help("16-bit float (2 bytes)"),
            Precision::U16 => v.help("16-bit unsigned normalised, values in [0, 1] (2 bytes)"),
            Precision::U8 => v.help("8-bit unsigned normalised, values in [0, 1] (1 byte)"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neubauer_names_match_the_labels() {
        for (i, n) in NEUBAUER.iter().enumerate() {
            let m = Method::Neubauer {
                iterations: i as u32 + 1,
            };
            assert_eq!(*n, m.label());
        }
        assert_eq!(NEUBAUER.len() as u32, Method::MAX_NEUBAUER_ITERATIONS);
    }

    /// The flags accept exactly what `Method::parse` / `Precision::parse` accept (the strings
    /// scripts pass), and give back the same values.
    #[test]
    fn typed_values_accept_what_the_strings_did() {
        for s in [
            "linear",
            "neubauer",
            "neubauer-1",
            "neubauer-3",
            "neubauer-16",
            "exact",
        ] {
            let m = MethodArg::from_str(s, false).unwrap();
            assert_eq!(Some(m.0), Method::parse(s), "{s}");
        }
        for s in ["neubauer-0", "neubauer-17", "cubic"] {
            assert!(MethodArg::from_str(s, false).is_err(), "{s}");
            assert!(Method::parse(s).is_none(), "{s}");
        }
        for p in Precision::ALL {
            assert_eq!(PrecisionArg::from_str(p.label(), false).unwrap().0, p);
        }
    }
}

/// `--storage`: how a dense chunk's samples are stored on the backend.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum StorageArg {
    Dense,
    Sparse,
}

impl StorageArg {
    pub fn storage(self) -> terrain_core::packed::Storage {
        match self {
            StorageArg::Dense => terrain_core::packed::Storage::Dense,
            StorageArg::Sparse => terrain_core::packed::Storage::Sparse,
        }
    }
}
