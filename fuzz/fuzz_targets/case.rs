//! Any text as a case file: parsed and checked, an error or a case, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = fluoreg_io::case::parse_case(std::path::Path::new("case.toml"), text)
        .map(|file| file.method.validate());
});
