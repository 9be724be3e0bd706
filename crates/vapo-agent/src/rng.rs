//! The state of a ChaCha8 generator as a tensor, so checkpoints resume its stream exactly.

use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

/// Seed (4 words), stream and the 128-bit word position, as 7 int64 values.
pub fn rng_state(rng: &ChaCha8Rng) -> Tensor {
    let seed = rng.get_seed();
    let mut words: Vec<i64> = seed
        .chunks(8)
        .map(|chunk| i64::from_le_bytes(chunk.try_into().expect("8 bytes")))
        .collect();
    let position = rng.get_word_pos();
    words.push(rng.get_stream() as i64);
    words.push(position as u64 as i64);
    words.push((position >> 64) as u64 as i64);
    Tensor::from_slice(&words)
}

/// The generator [`rng_state`] describes.
pub fn restore_rng(state: &Tensor) -> Result<ChaCha8Rng, String> {
    use rand::SeedableRng;
    if state.kind() != Kind::Int64 || state.numel() != 7 {
        return Err(format!(
            "a generator state is 7 int64 values, got {:?} {:?}",
            state.kind(),
            state.size()
        ));
    }
    let words = Vec::<i64>::try_from(state).map_err(|e| e.to_string())?;
    let mut seed = [0u8; 32];
    for (chunk, word) in seed.chunks_mut(8).zip(&words[..4]) {
        chunk.copy_from_slice(&word.to_le_bytes());
    }
    let mut rng = ChaCha8Rng::from_seed(seed);
    rng.set_stream(words[4] as u64);
    rng.set_word_pos(u128::from(words[5] as u64) | (u128::from(words[6] as u64) << 64));
    Ok(rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn a_restored_generator_continues_the_stream() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let _: [u32; 5] = rng.random();
        let mut copy = restore_rng(&rng_state(&rng)).unwrap();
        let a: [u64; 8] = rng.random();
        let b: [u64; 8] = copy.random();
        assert_eq!(a, b);
    }
}
