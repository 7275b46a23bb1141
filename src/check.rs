//! The rule checker every parameter struct validates itself with: [`Checker`] collects the
//! [`Violation`]s of a configuration (key, value, rule); `config` then locates each in the file.
//!
//! A leaf module, so that every domain can own its parameters and their validation without
//! depending on `config`, which composes them.

use std::fmt;

/// One broken rule found by `validate`, before it is located in the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Violation {
    /// The dotted key.
    pub key: String,
    /// The value, formatted.
    pub value: String,
    /// What is allowed.
    pub rule: String,
}

/// Collects [`Violation`]s with small helpers for the common rules.
#[derive(Debug, Default)]
pub struct Checker {
    /// What was found so far.
    pub violations: Vec<Violation>,
}

impl Checker {
    /// Records a violation of `rule` by `key` unless `ok`.
    pub fn check(&mut self, ok: bool, key: &str, value: impl fmt::Display, rule: &str) {
        if !ok {
            self.violations.push(Violation {
                key: key.to_string(),
                value: value.to_string(),
                rule: rule.to_string(),
            });
        }
    }

    /// `value` must be finite and > 0.
    pub fn positive(&mut self, key: &str, value: f64) {
        self.check(
            value.is_finite() && value > 0.0,
            key,
            value,
            "must be a finite number > 0",
        );
    }

    /// `value` must be finite and ≥ 0.
    pub fn non_negative(&mut self, key: &str, value: f64) {
        self.check(
            value.is_finite() && value >= 0.0,
            key,
            value,
            "must be a finite number >= 0",
        );
    }

    /// `value` must be finite and within `[lo, hi]`.
    pub fn within(&mut self, key: &str, value: f64, lo: f64, hi: f64) {
        self.check(
            value.is_finite() && (lo..=hi).contains(&value),
            key,
            value,
            &format!("must be within [{lo}, {hi}]"),
        );
    }

    /// Integer `value` must be within `[lo, hi]`.
    pub fn within_u64(&mut self, key: &str, value: u64, lo: u64, hi: u64) {
        self.check(
            (lo..=hi).contains(&value),
            key,
            value,
            &format!("must be an integer within [{lo}, {hi}]"),
        );
    }

    /// `value` must be finite (any sign).
    pub fn finite(&mut self, key: &str, value: f64) {
        self.check(value.is_finite(), key, value, "must be a finite number");
    }
}
