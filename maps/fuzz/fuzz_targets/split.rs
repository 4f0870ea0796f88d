//! Splits one fuzz input into up to `N` files: each part is preceded by its length as one
//! little-endian u16 (the last part takes the rest).
pub fn split<const N: usize>(mut data: &[u8]) -> [&[u8]; N] {
    let mut out = [&[][..]; N];
    for (i, slot) in out.iter_mut().enumerate() {
        if i + 1 == N || data.len() < 2 {
            *slot = data;
            data = &[];
            continue;
        }
        let n = (u16::from_le_bytes([data[0], data[1]]) as usize).min(data.len() - 2);
        *slot = &data[2..2 + n];
        data = &data[2 + n..];
    }
    out
}
