//! The log's message types: ArduPilot's names and field layouts (type characters, labels,
//! units, multipliers) where ArduCopter has the message, so its tools (pymavlink's DFReader,
//! MAVExplorer, UAV Log Viewer) read them by label. Where Kestrel has no value for one of
//! ArduPilot's fields the recorder writes NaN (float fields) or 0 (integers), as
//! `docs/logs.md` lists; Kestrel's own fields go after ArduPilot's.
//!
//! Type ids are this log's own (every reader takes them from the FMT records); they keep
//! clear of FMT (128), UNIT (177), MULT (178) and FMTU (180).

use kestrel_dataflash::Format;

/// PARM: a parameter's value and default, ArduPilot's.
pub const PARM: Format = Format {
    id: 64,
    name: "PARM",
    types: "QNff",
    labels: "TimeUS,Name,Value,Default",
    units: "s---",
    mults: "F---",
};

/// MODE: a mode change, with ArduCopter's mode number and ArduPilot's ModeReason.
pub const MODE: Format = Format {
    id: 65,
    name: "MODE",
    types: "QMBB",
    labels: "TimeUS,Mode,ModeNum,Rsn",
    units: "s---",
    mults: "F---",
};

/// EV: an event by ArduPilot's LogEvent id.
pub const EV: Format = Format {
    id: 66,
    name: "EV",
    types: "QB",
    labels: "TimeUS,Id",
    units: "s-",
    mults: "F-",
};

/// ERR: a failsafe or error by ArduPilot's LogErrorSubsystem and error code.
pub const ERR: Format = Format {
    id: 67,
    name: "ERR",
    types: "QBB",
    labels: "TimeUS,Subsys,ECode",
    units: "s--",
    mults: "F--",
};

/// MSG: a text message (every STATUSTEXT the vehicle sends), ArduPilot's.
pub const MSG: Format = Format {
    id: 68,
    name: "MSG",
    types: "QZ",
    labels: "TimeUS,Message",
    units: "s-",
    mults: "F-",
};

/// IMU: the gyro and accelerometer sample the step used, ArduPilot's.
pub const IMU: Format = Format {
    id: 69,
    name: "IMU",
    types: "QBffffffIIfBBHH",
    labels: "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz",
    units: "s#EEEooo--O--zz",
    mults: "F-000000-----00",
};

/// ATT: desired and estimated attitude, degrees (ArduPilot 4.x's float layout).
pub const ATT: Format = Format {
    id: 70,
    name: "ATT",
    types: "QffffffB",
    labels: "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,AEKF",
    units: "sddddhh-",
    mults: "F000000-",
};

/// RATE: body rates (deg/s), normalised axis outputs, vertical acceleration (cm/s/s).
pub const RATE: Format = Format {
    id: 71,
    name: "RATE",
    types: "Qffffffffffff",
    labels: "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut",
    units: "skk-kk-kk-oo-",
    mults: "F?????????BB-",
};

/// ArduPilot's PID fields plus the modified PID's D2 (`pid.rs`): Tar/Act/Err are the axis's
/// reference and measured angle (rad) or height (m); P, I, D, FF, D2 are its terms (N m, N).
const PID_TYPES: &str = "QfffffffffBf";
const PID_LABELS: &str = "TimeUS,Tar,Act,Err,P,I,D,FF,Dmod,SRate,Limit,D2";
const PID_UNITS: &str = "s-----------";
const PID_MULTS: &str = "F-----------";

const fn pid(id: u8, name: &'static str) -> Format {
    Format {
        id,
        name,
        types: PID_TYPES,
        labels: PID_LABELS,
        units: PID_UNITS,
        mults: PID_MULTS,
    }
}

/// PIDR: the roll loop's terms.
pub const PIDR: Format = pid(72, "PIDR");
/// PIDP: the pitch loop's terms.
pub const PIDP: Format = pid(73, "PIDP");
/// PIDY: the yaw loop's terms.
pub const PIDY: Format = pid(74, "PIDY");
/// PIDA: the altitude loop's terms.
pub const PIDA: Format = pid(75, "PIDA");

/// CTUN: throttle and altitude control, ArduCopter's.
pub const CTUN: Format = Format {
    id: 76,
    name: "CTUN",
    types: "Qffffffefffhh",
    labels: "TimeUS,ThI,ABst,ThO,ThH,DAlt,Alt,BAlt,DSAlt,SAlt,TAlt,DCRt,CRt",
    units: "s----mmmmmmnn",
    mults: "F----00B000BB",
};

/// BARO: the barometer's sample, ArduPilot's.
pub const BARO: Format = Format {
    id: 77,
    name: "BARO",
    types: "QBffcfIffB",
    labels: "TimeUS,I,Alt,Press,Temp,CRt,SMS,Offset,GndTemp,Health",
    units: "s#mPOnsmO-",
    mults: "F-00B0C?0-",
};

/// MAG: the compass's field (milligauss), ArduPilot's.
pub const MAG: Format = Format {
    id: 78,
    name: "MAG",
    types: "QBhhhhhhhhhBI",
    labels: "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S",
    units: "s#GGGGGGGGG-s",
    mults: "F-CCCCCCCCC-F",
};

/// GPS: one receiver epoch, ArduPilot's.
pub const GPS: Format = Format {
    id: 79,
    name: "GPS",
    types: "QBBIHBcLLeffffB",
    labels: "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U",
    units: "s#-s-S-DUmnhnh-",
    mults: "F--C-0BGGB000--",
};

/// XKFK: Kestrel's navigation filter's solution (attitude, velocity, position about the
/// origin, its status bits). Not ArduPilot's XKF1: that one's dPD, gyro-bias and OH fields
/// have no counterpart the filter exposes.
pub const XKFK: Format = Format {
    id: 80,
    name: "XKFK",
    types: "QfffffffffH",
    labels: "TimeUS,Roll,Pitch,Yaw,VN,VE,VD,PN,PE,PD,Flags",
    units: "sdddnnnmmm-",
    mults: "F000000000-",
};

/// POS: the estimated position, ArduPilot's.
pub const POS: Format = Format {
    id: 81,
    name: "POS",
    types: "QLLfff",
    labels: "TimeUS,Lat,Lng,Alt,RelHomeAlt,RelOriginAlt",
    units: "sDUmmm",
    mults: "FGG000",
};

/// RCIN: the pilot's channels 1..14 (µs, 0: none), ArduPilot's.
pub const RCIN: Format = Format {
    id: 82,
    name: "RCIN",
    types: "QHHHHHHHHHHHHHH",
    labels: "TimeUS,C1,C2,C3,C4,C5,C6,C7,C8,C9,C10,C11,C12,C13,C14",
    units: "sYYYYYYYYYYYYYY",
    mults: "F--------------",
};

/// RCOU: the outputs written to the motors (C1..C4, µs; the rest 0), ArduPilot's.
pub const RCOU: Format = Format {
    id: 83,
    name: "RCOU",
    types: "QHHHHHHHHHHHHHH",
    labels: "TimeUS,C1,C2,C3,C4,C5,C6,C7,C8,C9,C10,C11,C12,C13,C14",
    units: "sYYYYYYYYYYYYYY",
    mults: "F--------------",
};

/// BAT: the battery monitor's reading, ArduPilot's (CurrTot mAh, EnrgTot Wh).
pub const BAT: Format = Format {
    id: 84,
    name: "BAT",
    types: "QBfffffcf",
    labels: "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res",
    units: "s#vvAiJOw",
    mults: "F-000!/?0",
};

/// PM: the loop's timing over a window (`loop_stats`), ArduPilot's.
pub const PM: Format = Format {
    id: 85,
    name: "PM",
    types: "QHHHIIHHIIIIII",
    labels: "TimeUS,LR,NLon,NL,MaxT,Mem,Load,ErrL,IntE,ErrC,SPIC,I2CC,I2CI,Ex",
    units: "sz---b%------s",
    mults: "F----0A------F",
};

/// CMD: a mission item, ArduPilot's.
pub const CMD: Format = Format {
    id: 86,
    name: "CMD",
    types: "QHHHffffLLfB",
    labels: "TimeUS,CTot,CNum,CId,Prm1,Prm2,Prm3,Prm4,Lat,Lng,Alt,Frame",
    units: "s-------DUm-",
    mults: "F-------GG0-",
};

/// DSF: the logger's own statistics, ArduPilot's (the writer puts its dropped records in `Dp`).
pub const DSF: Format = Format {
    id: 87,
    name: "DSF",
    types: "QIHIIII",
    labels: "TimeUS,Dp,Blk,Bytes,FMn,FMx,FAv",
    units: "s--b---",
    mults: "F--0---",
};

/// FFK: Kestrel's feed-forward profile (the reference angles the PID follows, and the
/// feed-forward torques), at the attitude rate.
pub const FFK: Format = Format {
    id: 88,
    name: "FFK",
    types: "Qffffff",
    labels: "TimeUS,RefR,RefP,RefY,FFR,FFP,FFY",
    units: "sddd---",
    mults: "F000---",
};

const ALL: &[Format] = &[
    PARM, MODE, EV, ERR, MSG, IMU, ATT, RATE, PIDR, PIDP, PIDY, PIDA, CTUN, BARO, MAG, GPS, XKFK,
    POS, RCIN, RCOU, BAT, PM, CMD, DSF, FFK,
];

/// Every format of the log, so the header declares them all.
pub fn all() -> &'static [Format] {
    ALL
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_one_a_writer_takes() {
        kestrel_dataflash::Writer::new(all()).unwrap();
    }

    #[test]
    fn att_and_rcou_keep_ardupilots_labels() {
        let labels = |f: Format| f.label_list().collect::<Vec<_>>();
        for l in ["TimeUS", "Roll", "Pitch", "Yaw"] {
            assert!(labels(ATT).contains(&l));
        }
        assert_eq!(&labels(RCOU)[..5], ["TimeUS", "C1", "C2", "C3", "C4"]);
        assert_eq!(&ATT.units[..1], "s");
        assert_eq!(&RCOU.units[1..5], "YYYY");
    }
}
