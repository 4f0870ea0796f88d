//! Value parsers of the numeric flags: clap refuses a value outside a flag's domain before the
//! command starts, naming the flag (`invalid value '-1' for '--t-max-diff <T_MAX_DIFF>': must
//! be a positive number`) rather than the library config field it ends up in.
//!
//! A flag that takes a negative value in its domain (or to be refused by its parser rather
//! than read as an unknown option) also sets `allow_negative_numbers = true`.

fn number(text: &str) -> Result<f64, String> {
    text.trim()
        .parse::<f64>()
        .map_err(|_| format!("`{text}` is not a number"))
}

/// A whole number, and whether it is at least `min`; negative numbers are read so that their
/// error is the domain's, not "not a number".
fn count(text: &str, min: usize, domain: &str) -> Result<usize, String> {
    let n = text
        .trim()
        .parse::<i64>()
        .map_err(|_| format!("`{text}` is not a whole number"))?;
    usize::try_from(n)
        .ok()
        .filter(|&n| n >= min)
        .ok_or_else(|| format!("must be {domain}"))
}

/// A finite number > 0.
pub fn positive(text: &str) -> Result<f64, String> {
    let v = number(text)?;
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        Err("must be a positive number".into())
    }
}

/// A finite number >= 0.
pub fn non_negative(text: &str) -> Result<f64, String> {
    let v = number(text)?;
    if v >= 0.0 && v.is_finite() {
        Ok(v + 0.0)
    } else {
        Err("must be 0 or a positive number".into())
    }
}

/// Any finite number.
pub fn finite(text: &str) -> Result<f64, String> {
    let v = number(text)?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err("must be a finite number".into())
    }
}

/// A fraction in [0, 1].
pub fn fraction(text: &str) -> Result<f64, String> {
    let v = number(text)?;
    if (0.0..=1.0).contains(&v) {
        Ok(v + 0.0)
    } else {
        Err("must be a fraction in [0, 1]".into())
    }
}

/// A count >= 1.
pub fn at_least_one(text: &str) -> Result<usize, String> {
    count(text, 1, "at least 1")
}

/// A sample size: 0 (all) or at least 4 (PnP's minimal set and one to check it).
pub fn zero_or_at_least_four(text: &str) -> Result<usize, String> {
    let domain = "0 (all) or at least 4";
    match count(text, 0, domain)? {
        1..=3 => Err(format!("must be {domain}")),
        n => Ok(n),
    }
}

/// An image size `WIDTHxHEIGHT`, each side 16..=8192 pixels.
pub fn image_size(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{text}` is not WIDTHxHEIGHT"))?;
    let parse = |v: &str| {
        v.trim()
            .parse::<u32>()
            .map_err(|_| format!("`{v}` is not a pixel count"))
    };
    let (w, h) = (parse(w)?, parse(h)?);
    if w < 16 || h < 16 || w > 8192 || h > 8192 {
        return Err("each side must be 16..=8192 pixels".into());
    }
    Ok((w, h))
}

/// A value of a library type read by the library's parser (feature kind, global descriptor,
/// shard spec), so that an unknown value is refused while parsing, naming the flag; the error
/// keeps the library's text without its `config: ` prefix.
pub fn library<T, E: std::fmt::Display>(
    parse: impl Fn(&str) -> Result<T, E> + Clone + Send + Sync + 'static,
) -> impl Fn(&str) -> Result<T, String> + Clone + Send + Sync + 'static {
    move |text| {
        parse(text).map_err(|e| {
            let m = e.to_string();
            match m.strip_prefix("config: ") {
                Some(rest) => rest.to_owned(),
                None => m,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_parser_takes_its_domain_and_refuses_the_rest() {
        assert_eq!(positive("0.5"), Ok(0.5));
        for bad in ["0", "-1", "nan", "inf", "x", ""] {
            assert!(positive(bad).is_err(), "{bad}");
        }
        assert_eq!(non_negative("0"), Ok(0.0));
        assert_eq!(non_negative("-0").map(f64::is_sign_positive), Ok(true));
        for bad in ["-0.1", "nan", "inf"] {
            assert!(non_negative(bad).is_err(), "{bad}");
        }
        assert_eq!(finite("-2.5"), Ok(-2.5));
        for bad in ["nan", "-inf"] {
            assert!(finite(bad).is_err(), "{bad}");
        }
        assert_eq!(fraction("1"), Ok(1.0));
        for bad in ["1.01", "-0.5", "nan"] {
            assert!(fraction(bad).is_err(), "{bad}");
        }
        assert_eq!(at_least_one(" 3 "), Ok(3));
        for bad in ["0", "-1", "1.5"] {
            assert!(at_least_one(bad).is_err(), "{bad}");
        }
        assert_eq!(zero_or_at_least_four("0"), Ok(0));
        assert_eq!(zero_or_at_least_four("4"), Ok(4));
        assert!(zero_or_at_least_four("3").is_err());
        assert_eq!(image_size("640X480"), Ok((640, 480)));
        for bad in ["640", "10x10", "640x9000", "ax480"] {
            assert!(image_size(bad).is_err(), "{bad}");
        }
        let shard = library(|s: &str| match s {
            "1" => Ok(1),
            _ => Err(format!("config: `{s}` is no shard")),
        });
        assert_eq!(shard("1"), Ok(1));
        assert_eq!(shard("x"), Err("`x` is no shard".into()));
        assert_eq!(
            zero_or_at_least_four("-1"),
            Err("must be 0 (all) or at least 4".into())
        );
        assert_eq!(at_least_one("-1"), Err("must be at least 1".into()));
    }
}
