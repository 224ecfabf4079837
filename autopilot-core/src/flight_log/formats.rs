//! The log's message types: ArduPilot's names and field layouts (type characters, labels,
//! units, multipliers) where ArduCopter has the message, so its tools read them by label.

use kestrel_dataflash::Format;

/// MSG: a text message (every STATUSTEXT the vehicle sends), ArduPilot's.
pub const MSG: Format = Format {
    id: 91,
    name: "MSG",
    types: "QZ",
    labels: "TimeUS,Message",
    units: "s-",
    mults: "F-",
};

/// DSF: the logger's own statistics, ArduPilot's (the writer puts its dropped records in `Dp`).
pub const DSF: Format = Format {
    id: 195,
    name: "DSF",
    types: "QIHIIII",
    labels: "TimeUS,Dp,Blk,Bytes,FMn,FMx,FAv",
    units: "s--b---",
    mults: "F--0---",
};

/// Every format of the log, so the header declares them all.
pub fn all() -> &'static [Format] {
    &[MSG, DSF]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_one_a_writer_takes() {
        kestrel_dataflash::Writer::new(all()).unwrap();
    }
}
