//! A small RON-to-JSON parser for `--set` values and `--params`, keeping enum variant names.
//!
//! RON's own self-describing parse (`ron::from_str::<serde_json::Value>`) drops variant names
//! (`Realtime` and `SpinThenWait(spin_us: 5)` cannot be told from a unit or a struct), so the
//! overridden tree could not be read back into typed enums. This parser writes serde's external
//! tagging instead: `Realtime` becomes `"Realtime"`, `Switch((plugin: "none"))` becomes
//! `{"Switch": {"plugin": "none"}}`. `Some(x)` is `x`, `None` is `null`, `()` is `{}` (no
//! parameters). Everything else follows RON: strings and chars with RON's escapes, `//` and
//! nested `/* */` comments, integers (`1_000`, `0x1F`, `0o17`, `0b101`, signs) and floats
//! (exponents). `inf`, `NaN` and numbers beyond f64's range are RON floats but have no JSON
//! form: they are [`ConfigError::NonFinite`], never a string or null.

use super::error::ConfigError;
use serde_json::Value;

/// Parses an override value (see the module doc); anything unparsable is taken as a string,
/// so `--set instance=bench-2` needs no quotes. A non-finite number is an error.
pub fn override_value(v: &str) -> Result<Value, ConfigError> {
    match ron_to_json(v) {
        Err(e @ ConfigError::NonFinite(_)) => Err(e),
        r => Ok(r.unwrap_or_else(|_| Value::String(v.trim().to_string()))),
    }
}

/// Like [`override_value`], but a non-finite number too is taken as a string (which the
/// plug-in then refuses as the wrong type).
pub fn parse_override_value(v: &str) -> Value {
    override_value(v).unwrap_or_else(|_| Value::String(v.trim().to_string()))
}

/// Converts RON text to JSON, keeping enum variant names (see the module doc). Errors are
/// [`ConfigError::NonFinite`] or [`ConfigError::Syntax`].
pub fn ron_to_json(text: &str) -> Result<Value, ConfigError> {
    let mut p = RonParser {
        s: text.as_bytes(),
        i: 0,
        non_finite: None,
    };
    let parsed = p.value().and_then(|v| {
        p.ws()?;
        if p.i != p.s.len() {
            // `p.i` is at an ASCII byte or the start of a character: the slice is valid.
            let rest = String::from_utf8_lossy(&p.s[p.i..]);
            return Err(format!("unexpected `{rest}` at byte {}", p.i));
        }
        Ok(v)
    });
    parsed.map_err(|message| match p.non_finite.take() {
        Some(token) => ConfigError::NonFinite(token),
        None => ConfigError::Syntax(message),
    })
}

struct RonParser<'a> {
    s: &'a [u8],
    i: usize,
    /// The token that made parsing fail by being NaN or infinite.
    non_finite: Option<String>,
}

fn is_ident_byte(c: u8) -> bool {
    c.is_ascii_alphanumeric() || c == b'_'
}

impl RonParser<'_> {
    fn rest(&self) -> &[u8] {
        &self.s[self.i..]
    }

    /// Skips whitespace, `//` line comments and (nested) `/* */` block comments.
    fn ws(&mut self) -> Result<(), String> {
        loop {
            while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
                self.i += 1;
            }
            if self.rest().starts_with(b"//") {
                while self.i < self.s.len() && self.s[self.i] != b'\n' {
                    self.i += 1;
                }
            } else if self.rest().starts_with(b"/*") {
                let start = self.i;
                let mut depth = 0usize;
                loop {
                    if self.rest().starts_with(b"/*") {
                        depth += 1;
                        self.i += 2;
                    } else if self.rest().starts_with(b"*/") {
                        depth -= 1;
                        self.i += 2;
                        if depth == 0 {
                            break;
                        }
                    } else if self.i < self.s.len() {
                        self.i += 1;
                    } else {
                        return Err(format!("unterminated comment at byte {start}"));
                    }
                }
            } else {
                return Ok(());
            }
        }
    }

    fn peek(&mut self) -> Result<Option<u8>, String> {
        self.ws()?;
        Ok(self.s.get(self.i).copied())
    }

    fn eat(&mut self, c: u8) -> Result<bool, String> {
        let hit = self.peek()? == Some(c);
        if hit {
            self.i += 1;
        }
        Ok(hit)
    }

    fn ident(&mut self) -> Result<Option<String>, String> {
        self.ws()?;
        let start = self.i;
        while self.i < self.s.len() && is_ident_byte(self.s[self.i]) {
            self.i += 1;
        }
        if self.i > start && !self.s[start].is_ascii_digit() {
            Ok(Some(
                String::from_utf8_lossy(&self.s[start..self.i]).into_owned(),
            ))
        } else {
            self.i = start;
            Ok(None)
        }
    }

    /// After `(`: is the content `ident:` (a struct)?
    fn struct_ahead(&mut self) -> Result<bool, String> {
        let save = self.i;
        let r = self.ident()?.is_some() && self.peek()? == Some(b':');
        self.i = save;
        Ok(r)
    }

    /// After an item: `,` or the closing bracket; true when the list is done.
    fn after_item(&mut self, close: u8) -> Result<bool, String> {
        if self.eat(b',')? {
            return self.eat(close);
        }
        if self.eat(close)? {
            return Ok(true);
        }
        Err(format!(
            "expected `,` or `{}` at byte {}",
            close as char, self.i
        ))
    }

    fn seq(&mut self, close: u8) -> Result<Vec<Value>, String> {
        let mut out = Vec::new();
        if self.eat(close)? {
            return Ok(out);
        }
        loop {
            out.push(self.value()?);
            if self.after_item(close)? {
                return Ok(out);
            }
        }
    }

    fn fields(&mut self, close: u8) -> Result<Value, String> {
        let mut m = serde_json::Map::new();
        if self.eat(close)? {
            return Ok(Value::Object(m));
        }
        loop {
            let key = match self.peek()? {
                Some(b'"') => self.string()?,
                _ => self
                    .ident()?
                    .ok_or_else(|| format!("expected a field name at byte {}", self.i))?,
            };
            if !self.eat(b':')? {
                return Err(format!("expected `:` after `{key}`"));
            }
            m.insert(key, self.value()?);
            if self.after_item(close)? {
                return Ok(Value::Object(m));
            }
        }
    }

    /// `(...)`: a struct becomes an object, `()` an empty object, `(x)` x, a tuple an array.
    fn parens(&mut self) -> Result<Value, String> {
        if self.struct_ahead()? {
            return self.fields(b')');
        }
        let mut items = self.seq(b')')?;
        Ok(match items.len() {
            0 => Value::Object(Default::default()),
            1 => items.remove(0),
            _ => Value::Array(items),
        })
    }

    fn value(&mut self) -> Result<Value, String> {
        match self.peek()? {
            None => Err("unexpected end".into()),
            Some(b'"') => self.string().map(Value::String),
            Some(b'\'') => self.char_literal().map(|c| Value::String(c.to_string())),
            Some(b'r') if matches!(self.s.get(self.i + 1), Some(b'"' | b'#')) => {
                self.raw_string().map(Value::String)
            }
            Some(b'[') => {
                self.i += 1;
                Ok(Value::Array(self.seq(b']')?))
            }
            Some(b'{') => {
                self.i += 1;
                self.fields(b'}')
            }
            Some(b'(') => {
                self.i += 1;
                self.parens()
            }
            Some(c) if c == b'-' || c == b'+' || c == b'.' || c.is_ascii_digit() => self.number(),
            Some(_) => self.word(),
        }
    }

    /// `true`, `false`, `None`, `Some(x)`, a variant with content `V(...)`, or a bare word.
    fn word(&mut self) -> Result<Value, String> {
        let id = self
            .ident()?
            .ok_or_else(|| format!("unexpected character at byte {}", self.i))?;
        match id.as_str() {
            "true" => return Ok(Value::Bool(true)),
            "false" => return Ok(Value::Bool(false)),
            "None" => return Ok(Value::Null),
            "inf" | "NaN" => return Err(self.refuse_non_finite(&id)),
            _ => {}
        }
        if !self.eat(b'(')? {
            return Ok(Value::String(id));
        }
        let inner = self.parens()?;
        if id == "Some" {
            return Ok(inner);
        }
        let mut m = serde_json::Map::new();
        m.insert(id, inner);
        Ok(Value::Object(m))
    }

    fn number(&mut self) -> Result<Value, String> {
        let start = self.i;
        while self.i < self.s.len()
            && (is_ident_byte(self.s[self.i]) || b"+-.".contains(&self.s[self.i]))
        {
            // A sign only starts the number or follows an exponent.
            let c = self.s[self.i];
            if (c == b'+' || c == b'-') && self.i > start && !b"eE".contains(&self.s[self.i - 1]) {
                break;
            }
            self.i += 1;
        }
        let token = String::from_utf8_lossy(&self.s[start..self.i]).replace('_', "");
        let unsigned = token.trim_start_matches(['+', '-']);
        if unsigned == "inf"
            || unsigned == "NaN"
            || token.parse::<f64>().is_ok_and(f64::is_infinite)
        {
            return Err(self.refuse_non_finite(&token));
        }
        parse_number(&token)
    }

    /// Remembers `token` as the reason parsing fails, for [`ConfigError::NonFinite`].
    fn refuse_non_finite(&mut self, token: &str) -> String {
        self.non_finite = Some(token.to_string());
        format!("`{token}` is not a finite number")
    }

    fn string(&mut self) -> Result<String, String> {
        let start = self.i;
        self.i += 1; // the opening quote
        let mut out = String::new();
        loop {
            match self.next_char(start)? {
                '"' => return Ok(out),
                '\\' => out.push(self.escape()?),
                c => out.push(c),
            }
        }
    }

    fn char_literal(&mut self) -> Result<char, String> {
        let start = self.i;
        self.i += 1;
        let c = match self.next_char(start)? {
            '\\' => self.escape()?,
            c => c,
        };
        if self.next_char(start)? != '\'' {
            return Err(format!(
                "char at byte {start} holds more than one character"
            ));
        }
        Ok(c)
    }

    /// `r"..."` or `r#"..."#` (any number of `#`): no escapes.
    fn raw_string(&mut self) -> Result<String, String> {
        let start = self.i;
        self.i += 1; // r
        let mut hashes = 0;
        while self.s.get(self.i) == Some(&b'#') {
            hashes += 1;
            self.i += 1;
        }
        if self.s.get(self.i) != Some(&b'"') {
            return Err(format!("bad raw string at byte {start}"));
        }
        self.i += 1;
        let mut close = vec![b'"'];
        close.extend(std::iter::repeat_n(b'#', hashes));
        let body = self.i;
        while !self.rest().starts_with(&close) {
            if self.i >= self.s.len() {
                return Err(format!("unterminated string at byte {start}"));
            }
            self.i += 1;
        }
        let out = String::from_utf8_lossy(&self.s[body..self.i]).into_owned();
        self.i += close.len();
        Ok(out)
    }

    /// The next UTF-8 character (whole), for strings starting at byte `start`.
    fn next_char(&mut self, start: usize) -> Result<char, String> {
        let rest = std::str::from_utf8(self.rest())
            .or_else(|e| std::str::from_utf8(&self.rest()[..e.valid_up_to()]))
            .map_err(|_| "invalid UTF-8".to_string())?;
        let c = rest
            .chars()
            .next()
            .ok_or_else(|| format!("unterminated string at byte {start}"))?;
        self.i += c.len_utf8();
        Ok(c)
    }

    /// After a backslash: RON's escapes `\' \" \\ \n \r \t \0 \xHH \u{H..}`.
    fn escape(&mut self) -> Result<char, String> {
        let at = self.i;
        let bad = || format!("invalid escape at byte {at}");
        match self.next_char(at)? {
            '\'' => Ok('\''),
            '"' => Ok('"'),
            '\\' => Ok('\\'),
            'n' => Ok('\n'),
            'r' => Ok('\r'),
            't' => Ok('\t'),
            '0' => Ok('\0'),
            'x' => {
                let hex = self.s.get(self.i..self.i + 2).ok_or_else(bad)?;
                let b = u8::from_str_radix(std::str::from_utf8(hex).map_err(|_| bad())?, 16)
                    .map_err(|_| bad())?;
                self.i += 2;
                b.is_ascii().then_some(b as char).ok_or_else(bad)
            }
            'u' => {
                let rest = self.rest();
                let close = rest.iter().position(|&b| b == b'}').ok_or_else(bad)?;
                if rest.first() != Some(&b'{') || !(2..=7).contains(&close) {
                    return Err(bad());
                }
                let hex = std::str::from_utf8(&rest[1..close]).map_err(|_| bad())?;
                let code = u32::from_str_radix(hex, 16).map_err(|_| bad())?;
                self.i += close + 1;
                char::from_u32(code).ok_or_else(bad)
            }
            _ => Err(bad()),
        }
    }
}

/// A RON number token (underscores removed) as a JSON number.
fn parse_number(token: &str) -> Result<Value, String> {
    let (negative, digits) = match token.as_bytes().first() {
        Some(b'-') => (true, &token[1..]),
        Some(b'+') => (false, &token[1..]),
        _ => (false, token),
    };
    let radix = match digits.get(..2) {
        Some("0x") => Some(16),
        Some("0o") => Some(8),
        Some("0b") => Some(2),
        _ => None,
    };
    if let Some(radix) = radix {
        let n = u64::from_str_radix(&digits[2..], radix)
            .map_err(|_| format!("bad number `{token}`"))?;
        return if negative {
            i64::try_from(n)
                .map(|n| Value::from(-n))
                .map_err(|_| format!("`{token}` is out of range"))
        } else {
            Ok(Value::from(n))
        };
    }
    if let Ok(n) = token.parse::<i64>() {
        return Ok(Value::from(n));
    }
    if let Ok(n) = token.parse::<u64>() {
        return Ok(Value::from(n));
    }
    if digits.starts_with(|c: char| c.is_ascii_alphabetic()) {
        return Err(format!("bad number `{token}`"));
    }
    let f: f64 = token.parse().map_err(|_| format!("bad number `{token}`"))?;
    serde_json::Number::from_f64(f)
        .map(Value::Number)
        .ok_or_else(|| format!("`{token}` has no JSON form"))
}

#[cfg(test)]
#[path = "ron_json_tests.rs"]
mod tests;
