//! End-to-end tests of ccrl live in `tests/`; this crate has no library code.
