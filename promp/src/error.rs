//! Typed errors of the ProMP engine.

/// Every way building, fitting, conditioning or evaluating a ProMP can fail.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PrompError {
    /// The number of basis functions is outside `1..=MAX_BASIS`.
    #[error(
        "basis.n: {n} outside 1..={max}; choose between 1 and {max} basis functions per dimension"
    )]
    BasisCount {
        /// Requested number of basis functions.
        n: usize,
        /// Capacity (`MAX_BASIS`).
        max: usize,
    },
    /// The basis width is not a positive finite number.
    #[error("basis.width: {width} is not a positive finite number (the paper uses 0.01)")]
    BasisWidth {
        /// Requested width h.
        width: f64,
    },
    /// The number of dimensions is outside `1..=MAX_DIMS`.
    #[error("dims: {dims} outside 1..={max}")]
    DimsCount {
        /// Requested number of dimensions.
        dims: usize,
        /// Capacity (`MAX_DIMS`).
        max: usize,
    },
    /// No demonstrations were given.
    #[error("no demonstrations given; a ProMP needs at least 2")]
    NoDemos,
    /// Fewer than two demonstrations (a covariance needs at least two).
    #[error(
        "only {got} demonstration(s) given; a ProMP needs at least 2 to estimate a covariance"
    )]
    TooFewDemos {
        /// Number of demonstrations given.
        got: usize,
    },
    /// A demonstration has fewer than two samples.
    #[error("demonstration {demo}: {got} sample(s); at least 2 are needed to define a phase")]
    TooFewSamples {
        /// Index of the demonstration (or 0 for a standalone one).
        demo: usize,
        /// Number of samples.
        got: usize,
    },
    /// Time stamps and sample rows disagree in count.
    #[error("demonstration {demo}: {t} time stamps but {rows} sample rows")]
    LengthMismatch {
        /// Index of the demonstration.
        demo: usize,
        /// Number of time stamps.
        t: usize,
        /// Number of rows of `y`.
        rows: usize,
    },
    /// A time stamp or sample value is NaN or infinite.
    #[error("demonstration {demo}: {what} at row {row}, column {col} is not finite ({value})")]
    NonFinite {
        /// Index of the demonstration.
        demo: usize,
        /// `"t"` or `"y"`.
        what: &'static str,
        /// Row (sample index).
        row: usize,
        /// Column (dimension; 0 for `t`).
        col: usize,
        /// Offending value.
        value: f64,
    },
    /// Time stamps are not strictly increasing.
    #[error("demonstration {demo}: time stamps not strictly increasing at row {row} ({prev} then {next}); sort the samples and drop duplicates")]
    NonMonotoneTime {
        /// Index of the demonstration.
        demo: usize,
        /// Row at which the order breaks.
        row: usize,
        /// Previous time stamp.
        prev: f64,
        /// Offending time stamp.
        next: f64,
    },
    /// Demonstrations disagree in their number of dimensions.
    #[error("demonstration {demo}: {got} dimensions, but demonstration 0 has {expected}")]
    DimsMismatch {
        /// Index of the offending demonstration.
        demo: usize,
        /// Its number of dimensions.
        got: usize,
        /// Dimensions of the first demonstration.
        expected: usize,
    },
    /// A fit or model option is invalid.
    #[error("{field}: {reason}")]
    InvalidOption {
        /// Name of the option.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The ridge system `ΦᵀΦ + λI` could not be factorised.
    #[error("demonstration {demo}: ridge system not positive definite; increase ridge_lambda")]
    SingularRidge {
        /// Index of the demonstration.
        demo: usize,
    },
    /// A vector or matrix has the wrong size.
    #[error("{what}: size {got}, expected {expected}")]
    Shape {
        /// What was being checked.
        what: &'static str,
        /// Size given (rows×cols flattened as text where useful).
        got: String,
        /// Size expected.
        expected: String,
    },
    /// A model parameter is NaN or infinite.
    #[error("{what}: entry {index} is not finite")]
    NonFiniteParameter {
        /// Which parameter.
        what: &'static str,
        /// Flat index of the entry.
        index: usize,
    },
    /// A covariance is not symmetric positive (semi-)definite.
    #[error("{what}: not positive definite ({detail})")]
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
        /// Extra detail, e.g. the minimum eigenvalue.
        detail: String,
    },
    /// An observation given to `condition` is invalid.
    #[error("observation {index}: {reason}")]
    Observation {
        /// Index of the observation in the slice.
        index: usize,
        /// What is wrong with it.
        reason: String,
    },
}
