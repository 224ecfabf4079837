//! The register-pointer protocol most I2C chips share: the first byte written after a start
//! sets the pointer, the bytes after it are written from there, a read reads from there, and
//! each byte moves the pointer as the chip's datasheet says (`next`).

use embedded_hal::i2c::{ErrorKind, Operation};

pub(crate) trait Registers {
    fn pointer(&mut self) -> &mut u8;
    fn read_register(&mut self, register: u8) -> u8;
    fn write_register(&mut self, register: u8, value: u8);
    /// Where the pointer goes after a byte of `register` was read or written.
    fn next(&self, register: u8, reading: bool) -> u8;
}

pub(crate) fn transfer<R: Registers>(
    chip: &mut R,
    operations: &mut [Operation<'_>],
) -> Result<(), ErrorKind> {
    // embedded-hal merges adjacent operations of one kind into one transfer (no repeated
    // start between them): only the first byte of a write after a start is the pointer.
    let mut pointer_set = false;
    for op in operations.iter_mut() {
        match op {
            Operation::Write(bytes) => {
                for &b in bytes.iter() {
                    if !pointer_set {
                        *chip.pointer() = b;
                        pointer_set = true;
                    } else {
                        let p = *chip.pointer();
                        chip.write_register(p, b);
                        *chip.pointer() = chip.next(p, false);
                    }
                }
            }
            Operation::Read(buf) => {
                pointer_set = false;
                for b in buf.iter_mut() {
                    let p = *chip.pointer();
                    *b = chip.read_register(p);
                    *chip.pointer() = chip.next(p, true);
                }
            }
        }
    }
    Ok(())
}
