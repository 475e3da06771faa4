//! DICOM bytes written by hand for the DICOM fuzz targets: a header that is well formed, so
//! that the fuzzer's bytes reach the frame checks and the decoders rather than the parser's
//! first refusal. Explicit VR little endian; each target adds its own elements.

/// One explicit-VR little-endian element with a 2-byte length (values over 65534 bytes cut).
pub fn short(out: &mut Vec<u8>, group: u16, element: u16, vr: &[u8; 2], value: &[u8]) {
    let value = &value[..value.len().min(0xFFFE)];
    out.extend(group.to_le_bytes());
    out.extend(element.to_le_bytes());
    out.extend(vr);
    out.extend((value.len() as u16).to_le_bytes());
    out.extend(value);
}

/// A text value padded with a space to even length.
pub fn text(s: &[u8]) -> Vec<u8> {
    padded(s, b' ')
}

/// A UID padded with a NUL to even length.
pub fn uid(s: &[u8]) -> Vec<u8> {
    padded(s, 0)
}

fn padded(s: &[u8], pad: u8) -> Vec<u8> {
    let mut v = s.to_vec();
    if v.len() % 2 == 1 {
        v.push(pad);
    }
    v
}

/// An item (FFFE,E000) of encapsulated pixel data, padded to even length.
pub fn item(out: &mut Vec<u8>, data: &[u8]) {
    let data = padded(data, 0);
    out.extend([0xFE, 0xFF, 0x00, 0xE0]);
    out.extend((data.len() as u32).to_le_bytes());
    out.extend(data);
}

/// The 128-byte preamble, `DICM`, the file meta group of an X-ray angiography image under
/// the transfer syntax `syntax`, and the dataset's SOP class and modality.
pub fn xa_header(syntax: &[u8]) -> Vec<u8> {
    const XA: &[u8] = b"1.2.840.10008.5.1.4.1.1.12.1";
    // FileMetaInformationVersion: OB, a 4-byte length, written by hand.
    let mut meta = vec![0x02, 0x00, 0x01, 0x00, b'O', b'B', 0, 0, 2, 0, 0, 0, 0, 1];
    short(&mut meta, 0x0002, 0x0002, b"UI", &uid(XA));
    short(&mut meta, 0x0002, 0x0003, b"UI", &uid(b"1.2.3.4"));
    short(&mut meta, 0x0002, 0x0010, b"UI", &uid(syntax));
    let mut out = vec![0u8; 128];
    out.extend(b"DICM");
    out.extend([0x02, 0x00, 0x00, 0x00, b'U', b'L', 4, 0]);
    out.extend((meta.len() as u32).to_le_bytes());
    out.extend(meta);
    short(&mut out, 0x0008, 0x0016, b"UI", &uid(XA));
    short(&mut out, 0x0008, 0x0060, b"CS", &text(b"XA"));
    out
}

/// The start of encapsulated PixelData (7FE0,0010): OB of undefined length.
pub const ENCAPSULATED_PIXEL_DATA: [u8; 12] = [
    0xE0, 0x7F, 0x10, 0x00, b'O', b'B', 0, 0, 0xFF, 0xFF, 0xFF, 0xFF,
];

/// The sequence delimiter (FFFE,E0DD) that ends encapsulated pixel data.
pub const SEQUENCE_END: [u8; 8] = [0xFE, 0xFF, 0xDD, 0xE0, 0, 0, 0, 0];
