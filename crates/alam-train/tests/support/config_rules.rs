//! Shared by the config-key tests of alam-train and alam-eval: what a numeric key accepts, the
//! values each rule forbids, and a check that every numeric key of a config has a rule and that
//! its forbidden values are refused by an error naming the key.

// Each crate's test uses its own subset of the rules.
#![allow(dead_code)]

use toml::Value;

/// What a key accepts.
#[derive(Clone, Copy, Debug)]
pub enum Rule {
    /// Any value of its type (seeds, switches where 0 means off).
    Any,
    /// A finite number.
    Finite,
    /// A finite number > 0.
    Positive,
    /// A finite number ≥ 0.
    NonNegative,
    /// A finite number ≤ 0 (a penalty).
    NonPositive,
    /// In [0, 1].
    Probability,
    /// In (0, 1].
    UnitOpen,
    /// An integer ≥ 1.
    Count,
    /// [lo, hi], finite, lo ≤ hi.
    Range,
    /// [lo, hi], 0 ≤ lo ≤ hi.
    RangeNonNegative,
    /// [lo, hi], 0 < lo ≤ hi.
    RangePositive,
    /// [a, b], 0 ≤ a ≤ b ≤ 1.
    RangeProbability,
    /// Layer sizes, each ≥ 1 (may be empty).
    Sizes,
    /// Layer sizes, each ≥ 1, at least one.
    SomeSizes,
}

use Rule::*;

/// The values `rule` forbids.
pub fn bad_values(rule: Rule) -> Vec<Value> {
    let f = Value::Float;
    let pair = |a: f64, b: f64| Value::Array(vec![f(a), f(b)]);
    let sizes = |v: &[i64]| Value::Array(v.iter().map(|&x| Value::Integer(x)).collect());
    let unordered = [pair(1.0, -1.0), pair(f64::NAN, 1.0), pair(0.0, f64::INFINITY)];
    match rule {
        Any => vec![],
        Finite => vec![f(f64::NAN), f(f64::INFINITY)],
        Positive => vec![f(0.0), f(-1.0), f(f64::NAN), f(f64::INFINITY)],
        NonNegative => vec![f(-1.0), f(f64::NAN), f(f64::INFINITY)],
        NonPositive => vec![f(1.0), f(f64::NAN), f(f64::NEG_INFINITY)],
        Probability => vec![f(-0.1), f(1.5), f(f64::NAN)],
        UnitOpen => vec![f(0.0), f(1.5), f(f64::NAN)],
        Count => vec![Value::Integer(0)],
        Range => unordered.to_vec(),
        RangeNonNegative => [&unordered[..], &[pair(-1.0, 1.0)]].concat(),
        RangePositive => [&unordered[..], &[pair(0.0, 1.0)]].concat(),
        RangeProbability => [&unordered[..], &[pair(-0.1, 0.5), pair(0.5, 1.5)]].concat(),
        Sizes => vec![sizes(&[8, 0])],
        SomeSizes => vec![sizes(&[8, 0]), sizes(&[])],
    }
}

/// Every numeric leaf (numbers and arrays of numbers) under `v`, with its dotted path.
pub fn numeric_keys(v: &Value, path: &str, out: &mut Vec<String>) {
    let join = |k: &str| if path.is_empty() { k.to_string() } else { format!("{path}.{k}") };
    match v {
        Value::Table(t) => t.iter().for_each(|(k, v)| numeric_keys(v, &join(k), out)),
        Value::Integer(_) | Value::Float(_) => out.push(path.to_string()),
        Value::Array(a) if a.iter().all(|x| matches!(x, Value::Integer(_) | Value::Float(_))) => {
            out.push(path.to_string())
        }
        _ => {}
    }
}

pub fn set(root: &mut Value, path: &str, value: Value) {
    let mut v = root;
    let parts: Vec<&str> = path.split('.').collect();
    for p in &parts[..parts.len() - 1] {
        v = v.get_mut(*p).unwrap_or_else(|| panic!("{path}"));
    }
    v.as_table_mut().unwrap().insert(parts[parts.len() - 1].to_string(), value);
}

/// Every numeric key of `root` must have a rule in `rules` (`*` in a rule's key matches any one
/// key segment); each forbidden value set into `root` must make `parse` fail with an error that
/// names the key. Returns how many bad values were tried.
pub fn check_every_key(root: &Value, rules: &[(&str, Rule)], parse: impl Fn(&str) -> Result<(), String>) -> usize {
    let matches = |pattern: &str, key: &str| {
        let (p, k): (Vec<&str>, Vec<&str>) = (pattern.split('.').collect(), key.split('.').collect());
        p.len() == k.len() && p.iter().zip(&k).all(|(a, b)| *a == "*" || a == b)
    };
    let rule = |key: &str| {
        rules.iter().find(|(p, _)| *p == key).or_else(|| rules.iter().find(|(p, _)| matches(p, key))).map(|(_, r)| *r)
    };
    let mut keys = Vec::new();
    numeric_keys(root, "", &mut keys);
    let missing: Vec<&String> = keys.iter().filter(|k| rule(k).is_none()).collect();
    assert!(missing.is_empty(), "numeric keys without a rule (add them with their range): {missing:?}");
    let (mut accepted, mut checked) = (Vec::new(), 0);
    for key in &keys {
        for bad in bad_values(rule(key).unwrap()) {
            let mut edited = root.clone();
            set(&mut edited, key, bad.clone());
            checked += 1;
            match parse(&toml::to_string(&edited).unwrap()) {
                Ok(()) => accepted.push(format!("{key} = {bad}")),
                Err(e) if !e.contains(key.as_str()) => {
                    accepted.push(format!("{key} = {bad}: the error does not name it: {e}"))
                }
                Err(_) => {}
            }
        }
    }
    assert!(accepted.is_empty(), "{} of {checked} bad values went through:\n{}", accepted.len(), accepted.join("\n"));
    checked
}
