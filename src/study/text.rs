//! The free text a request may carry (study and parameter names, client ids, failure reasons):
//! what is accepted. Bounded, so that nothing a client stores costs unbounded memory later, and
//! free of control characters, so that it prints and logs as what it is.

/// One thing wrong with a request, at a JSON pointer (RFC 6901) into it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Violation {
    pub pointer: String,
    pub detail: String,
}

impl Violation {
    pub fn new(pointer: impl Into<String>, detail: impl Into<String>) -> Self {
        Self {
            pointer: pointer.into(),
            detail: detail.into(),
        }
    }
}

/// The longest study name, token name or failure reason, in characters (Unicode scalar
/// values, as JSON Schema's `maxLength` counts them; at most four bytes each).
pub const MAX_TEXT: usize = 1000;

/// The longest client id, in characters: it is indexed, and a PostgreSQL index entry holds at
/// most 2704 bytes (500 characters take at most 2000).
pub const MAX_CLIENT_ID: usize = 500;

/// The length of `text` as the bounds count it: characters, not bytes.
pub fn length(text: &str) -> usize {
    text.chars().count()
}

/// Checks a piece of text named `what`: 1 to `max` characters, not blank, no control
/// characters.
pub fn check(what: &str, text: &str, max: usize) -> Result<(), String> {
    if text.trim().is_empty() {
        return Err(format!("{what} must not be empty or blank"));
    }
    let n = length(text);
    if n > max {
        return Err(format!("{what} must be at most {max} characters, got {n}"));
    }
    if let Some(c) = text.chars().find(|c| c.is_control()) {
        return Err(format!(
            "{what} must not contain control characters (found U+{:04X})",
            u32::from(c)
        ));
    }
    Ok(())
}

/// Escapes a name for use as a JSON pointer segment (RFC 6901).
pub fn pointer_segment(name: &str) -> String {
    name.replace('~', "~0").replace('/', "~1")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_bounded_and_printable() {
        assert!(check("name", "mug grasp", 100).is_ok());
        assert!(check("name", "  ", 100).is_err());
        assert!(check("name", &"x".repeat(101), 100).is_err());
        // Characters, as the OpenAPI document's maxLength counts them, not bytes.
        assert!(check("name", &"é".repeat(100), 100).is_ok());
        assert!(
            check("name", &"é".repeat(101), 100)
                .unwrap_err()
                .contains("got 101")
        );
        assert!(check("name", "a\0b", 100).unwrap_err().contains("U+0000"));
        assert_eq!(pointer_segment("a/b~c"), "a~1b~0c");
    }
}
