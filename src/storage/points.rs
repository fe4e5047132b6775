//! Unit-cube points as blobs of little-endian f64, exact to the bit.

use super::{Result, StorageError};

pub fn encode(point: &[f64]) -> Vec<u8> {
    point.iter().flat_map(|v| v.to_le_bytes()).collect()
}

pub fn decode(blob: &[u8]) -> Result<Vec<f64>> {
    if !blob.len().is_multiple_of(8) {
        return Err(StorageError::Corrupt(format!(
            "point blob of {} bytes",
            blob.len()
        )));
    }
    Ok(blob
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().expect("chunks of 8")))
        .collect())
}

#[cfg(test)]
mod tests {
    #[test]
    fn points_round_trip_bit_for_bit() {
        let p = [0.1, 1.0 / 3.0, f64::MIN_POSITIVE, 1.0 - f64::EPSILON];
        let back = super::decode(&super::encode(&p)).unwrap();
        assert!(p.iter().zip(&back).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(super::decode(&[0; 7]).is_err());
    }
}
