//! Range checks of command-line values, as clap value parsers: a value out of its range is
//! refused while the arguments are parsed (exit code 2, clap's message naming the argument and
//! the range), before the command starts anything. Counts use clap's own ranged integer
//! parsers (`clap::value_parser!(u64).range(1..)`); lengths of time and periods, which clap
//! has no ranged parser for, use [`seconds_within`] and [`within`].

/// A value outside its range, in words.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("must be {range}, got {given}")]
pub struct OutOfRange {
    /// What was given.
    pub given: String,
    /// The range, in words (`within 0..=600 s and above 0`).
    pub range: String,
}

/// A parser of a length of time in seconds: finite, above 0 and within `min..=max`.
pub fn seconds_within(
    min: f64,
    max: f64,
) -> impl Fn(&str) -> Result<f64, OutOfRange> + Clone + Send + Sync + 'static {
    move |s| {
        let range = || format!("within {min}..={max} s and above 0");
        match s.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 && (min..=max).contains(&v) => Ok(v),
            _ => Err(OutOfRange {
                given: s.to_owned(),
                range: range(),
            }),
        }
    }
}

/// A parser of a finite number within `min..=max`, in `unit` (`ms`).
pub fn within(
    min: f64,
    max: f64,
    unit: &'static str,
) -> impl Fn(&str) -> Result<f64, OutOfRange> + Clone + Send + Sync + 'static {
    move |s| match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (min..=max).contains(&v) => Ok(v),
        _ => Err(OutOfRange {
            given: s.to_owned(),
            range: format!("within {min}..={max} {unit}"),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_within_takes_its_range_and_refuses_zero_nan_and_words() {
        let p = seconds_within(0.0, 600.0);
        assert_eq!(p("600"), Ok(600.0));
        assert_eq!(p(" 0.5"), Ok(0.5));
        for bad in ["0", "-1", "600.1", "NaN", "inf", "ten"] {
            let e = p(bad).unwrap_err();
            assert_eq!(e.given, bad);
            assert_eq!(
                e.to_string(),
                format!("must be within 0..=600 s and above 0, got {bad}")
            );
        }
        assert!(seconds_within(2.0, 10.0)("1.5").is_err());
    }

    #[test]
    fn within_takes_its_bounds_and_names_its_unit() {
        let p = within(1.0, 10_000.0, "ms");
        assert_eq!(p("1"), Ok(1.0));
        assert_eq!(p("10000"), Ok(10_000.0));
        assert_eq!(
            p("0.5").unwrap_err().to_string(),
            "must be within 1..=10000 ms, got 0.5"
        );
    }

    #[test]
    fn clap_refuses_a_value_out_of_range_while_parsing() {
        use clap::Parser;
        #[derive(Debug, Parser)]
        struct Args {
            #[arg(long, default_value_t = 20.0, value_parser = seconds_within(1.0, 60.0))]
            seconds: f64,
            #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
            count: u64,
        }
        assert_eq!(Args::try_parse_from(["x"]).unwrap().seconds, 20.0);
        assert_eq!(
            Args::try_parse_from(["x", "--seconds", "30"])
                .unwrap()
                .seconds,
            30.0
        );
        let e = Args::try_parse_from(["x", "--seconds", "0"]).unwrap_err();
        assert_eq!(e.kind(), clap::error::ErrorKind::ValueValidation);
        assert!(e.to_string().contains("--seconds"), "{e}");
        assert!(e.to_string().contains("within 1..=60 s"), "{e}");
        let e = Args::try_parse_from(["x", "--count", "0"]).unwrap_err();
        assert_eq!(e.kind(), clap::error::ErrorKind::ValueValidation);
    }
}
