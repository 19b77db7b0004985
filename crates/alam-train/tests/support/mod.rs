//! Test support shared by this crate's tests (and alam-eval's, by path).

pub mod config_rules;
