//! Value parsers of the `pendulum` arguments that [`pendulum_runtime::cli`] does not have, and
//! the upper bounds on every size the CLI accepts.
//!
//! Each bound caps something that allocates or runs in proportion to the value (a grid of
//! `--intervals` collocation intervals, `--runs` simulations, a list of starts), so that a
//! typo such as `--intervals 100000000` is refused at once instead of running until the kernel
//! kills the process. The bounds are far above what the project's rigs need (the triple
//! swing-up converges on 60–150 intervals, a sweep uses 200 runs) and are stated in each
//! option's `--help`.

/// Most collocation intervals of a grid (`--intervals`, `--coarse`, `--max-intervals`): the
/// finest mesh the project uses is 600 (the refinement cap), and the SQP's memory and time
/// grow with it.
pub const MAX_INTERVALS: usize = 5000;
/// Most duration guesses in a list (`--guesses`, `--retry-guesses`): every guess is a full
/// multi-start solve per direction pattern.
pub const MAX_GUESSES: usize = 100;
/// Most random starts per (pattern, guess) (`--starts`).
pub const MAX_STARTS: usize = 1000;
/// Most SQP iterations per solve (`--max-iter`; default 1000).
pub const MAX_SQP_ITERATIONS: usize = 100_000;
/// Most mesh-refinement rounds (`--refinements`; each re-solves on a finer mesh).
pub const MAX_REFINEMENTS: usize = 100;
/// Most runs of a sweep (`--runs`; default 200).
pub const MAX_RUNS: usize = 100_000;
/// Longest balance window after the plan [s] (`sweep --balance`): every run simulates plan
/// duration + window at 1 kHz.
pub const MAX_BALANCE_S: f64 = 3600.0;
/// Most Levenberg–Marquardt iterations per fit (`identify --max-iterations`; default 60).
pub const MAX_FIT_ITERATIONS: usize = 10_000;
/// Largest half window of the measured cart acceleration [samples] (`--accel-window`;
/// default 15).
pub const MAX_ACCEL_WINDOW: usize = 1000;
/// An integer in `MIN..=MAX` (use as `value_parser = count::<2, MAX_INTERVALS>`).
pub fn count<const MIN: usize, const MAX: usize>(s: &str) -> Result<usize, String> {
    let v: usize = s
        .trim()
        .parse()
        .map_err(|e| format!("{s:?}: {e} (expected an integer in {MIN}..={MAX})"))?;
    if (MIN..=MAX).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} is out of range: must be in {MIN}..={MAX}"))
    }
}

/// A comma-separated list of at most [`MAX_GUESSES`] durations [s], each finite and > 0.
pub fn durations(s: &str) -> Result<Vec<f64>, String> {
    // Counted before parsing: the list's length is the bound, not the text's.
    let n = s.split(',').count();
    if n > MAX_GUESSES {
        return Err(format!("{n} durations: at most {MAX_GUESSES}"));
    }
    let v = pendulum_runtime::cli::numbers(s)?;
    match v.iter().find(|t| **t <= 0.0) {
        Some(t) => Err(format!("{t}: durations must be > 0")),
        None => Ok(v),
    }
}

/// A comma-separated list of finite numbers >= 0 (weights).
pub fn weights(s: &str) -> Result<Vec<f64>, String> {
    let v = pendulum_runtime::cli::numbers(s)?;
    match v.iter().find(|w| **w < 0.0) {
        Some(w) => Err(format!("{w}: weights must be >= 0")),
        None => Ok(v),
    }
}

/// A relative parameter error F with 0 <= F < 0.5 (a link parameter stays positive).
pub fn fraction_below_half(s: &str) -> Result<f64, String> {
    let v = pendulum_runtime::cli::non_negative(s)?;
    if v < 0.5 {
        Ok(v)
    } else {
        Err(format!("{v}: must be in [0, 0.5)"))
    }
}

/// An angle [deg] in [0, 180].
pub fn degrees_0_180(s: &str) -> Result<f64, String> {
    let v = pendulum_runtime::cli::non_negative(s)?;
    if v <= 180.0 {
        Ok(v)
    } else {
        Err(format!("{v}: must be in [0, 180] deg"))
    }
}

/// An angle [deg] in (0, 180].
pub fn degrees_positive(s: &str) -> Result<f64, String> {
    let v = pendulum_runtime::cli::positive(s)?;
    if v <= 180.0 {
        Ok(v)
    } else {
        Err(format!("{v}: must be in (0, 180] deg"))
    }
}

/// A balance window [s] in (0, [`MAX_BALANCE_S`]].
pub fn balance_seconds(s: &str) -> Result<f64, String> {
    let v = pendulum_runtime::cli::positive(s)?;
    if v <= MAX_BALANCE_S {
        Ok(v)
    } else {
        Err(format!("{v}: must be in (0, {MAX_BALANCE_S}] s"))
    }
}

/// A hold before a transition [s] in [0, [`MAX_BALANCE_S`]].
pub fn hold_seconds(s: &str) -> Result<f64, String> {
    let v = pendulum_runtime::cli::non_negative(s)?;
    if v <= MAX_BALANCE_S {
        Ok(v)
    } else {
        Err(format!("{v}: must be in [0, {MAX_BALANCE_S}] s"))
    }
}

/// An equilibrium name such as `down-down-down` or `up-up-up` (the link count is checked
/// against the rig later).
pub fn equilibrium(s: &str) -> Result<String, String> {
    s.parse::<pendulum_model::Equilibrium>()
        .map(|_| s.to_string())
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_are_bounded_both_ways() {
        assert_eq!(count::<2, 5000>("60"), Ok(60));
        assert_eq!(count::<2, 5000>(" 5000 "), Ok(5000));
        assert!(count::<2, 5000>("1").unwrap_err().contains("2..=5000"));
        assert!(count::<2, 5000>("100000000")
            .unwrap_err()
            .contains("out of range"));
        assert!(count::<2, 5000>("-3").is_err());
        assert!(count::<2, 5000>("1e3").is_err());
        assert!(count::<0, 10>("99999999999999999999999").is_err());
    }

    #[test]
    fn duration_lists() {
        assert_eq!(durations("2,3.5, 4"), Ok(vec![2.0, 3.5, 4.0]));
        assert!(durations("4,-1").unwrap_err().contains("> 0"));
        assert!(durations("0").is_err());
        assert!(durations("").is_err());
        assert!(durations("2,inf").is_err());
        assert!(durations("nan").is_err());
        let long = vec!["1"; MAX_GUESSES + 1].join(",");
        assert!(durations(&long).unwrap_err().contains("at most"));
        assert_eq!(
            durations(&vec!["1"; MAX_GUESSES].join(",")).unwrap().len(),
            MAX_GUESSES
        );
    }

    #[test]
    fn ranges() {
        assert_eq!(fraction_below_half("0"), Ok(0.0));
        assert!(fraction_below_half("0.5").is_err());
        assert!(fraction_below_half("-0.1").is_err());
        assert!(degrees_0_180("181").is_err());
        assert!(degrees_positive("0").is_err());
        assert_eq!(balance_seconds("10"), Ok(10.0));
        assert!(balance_seconds("1e9").is_err());
        assert!(weights("1,-2").is_err());
        assert_eq!(weights("0,1"), Ok(vec![0.0, 1.0]));
        assert!(equilibrium("up-down").is_ok());
        assert!(equilibrium("sideways").is_err());
    }
}
