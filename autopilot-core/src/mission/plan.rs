//! QGroundControl's `.plan` (JSON, fileType "Plan"): `mission.items` (SimpleItems: command,
//! frame, params[7] with null for "unchanged", autoContinue, doJumpId), `plannedHomePosition`
//! (item 0), `geoFence.polygons` / `geoFence.circles` / `geoFence.breachReturn`, and
//! `rallyPoints.points`. ComplexItems (survey, corridor scan) are refused: they are QGC's own
//! pattern generators, not mission items. DO_JUMP's param1 is a doJumpId in the file and a
//! sequence number on the vehicle: translated both ways.

#![allow(deprecated)]

use super::{FormatError, Item, Location, MissionType, check_list, cmd, wpl};
use mavlink::dialects::ardupilotmega::MavFrame;
use serde_json::{Value, json};

/// The three lists of a mission file (MISSION's item 0 is home).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MissionSet {
    /// What AUTO flies, item 0 home.
    pub mission: Vec<Item>,
    /// Fence items.
    pub fence: Vec<Item>,
    /// Rally points.
    pub rally: Vec<Item>,
}

impl MissionSet {
    /// A list by type.
    pub fn list(&self, kind: MissionType) -> &[Item] {
        match kind {
            MissionType::Mission => &self.mission,
            MissionType::Fence => &self.fence,
            MissionType::Rally => &self.rally,
        }
    }
}

struct Reader<'a> {
    file: &'a str,
}

impl Reader<'_> {
    fn err(&self, path: &str, reason: impl Into<String>) -> FormatError {
        FormatError {
            file: self.file.to_owned(),
            at: Location::Path(path.to_owned()),
            reason: reason.into(),
        }
    }

    fn get<'v>(&self, v: &'v Value, path: &str, key: &str) -> Result<&'v Value, FormatError> {
        v.get(key)
            .ok_or_else(|| self.err(&join(path, key), "missing"))
    }

    fn array<'v>(&self, v: &'v Value, path: &str) -> Result<&'v Vec<Value>, FormatError> {
        v.as_array()
            .ok_or_else(|| self.err(path, format!("expected an array, got {}", kind(v))))
    }

    fn number(&self, v: &Value, path: &str) -> Result<f64, FormatError> {
        v.as_f64()
            .ok_or_else(|| self.err(path, format!("expected a number, got {}", kind(v))))
    }

    fn int(&self, v: &Value, path: &str, max: u64) -> Result<u64, FormatError> {
        v.as_u64()
            .filter(|n| *n <= max)
            .ok_or_else(|| self.err(path, format!("expected an integer 0..={max}, got {v}")))
    }

    /// `[lat, lon]` or `[lat, lon, alt]` in degrees, as fixed-point x, y.
    fn point(&self, v: &Value, path: &str) -> Result<(i32, i32, f32), FormatError> {
        let a = self.array(v, path)?;
        if a.len() < 2 {
            return Err(self.err(path, "expected [latitude, longitude]"));
        }
        let lat = self.number(&a[0], &format!("{path}[0]"))?;
        let lon = self.number(&a[1], &format!("{path}[1]"))?;
        let alt = match a.get(2) {
            Some(z) => self.number(z, &format!("{path}[2]"))?,
            None => 0.0,
        };
        if lat.abs() > 90.0 {
            return Err(self.err(
                &format!("{path}[0]"),
                format!("latitude {lat} out of range"),
            ));
        }
        if lon.abs() > 180.0 {
            return Err(self.err(
                &format!("{path}[1]"),
                format!("longitude {lon} out of range"),
            ));
        }
        Ok((
            (lat * 1e7).round() as i32,
            (lon * 1e7).round() as i32,
            alt as f32,
        ))
    }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_owned()
    } else {
        format!("{path}.{key}")
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// A `.plan` file's lists; `file` names it in errors, which give the JSON path.
pub fn read(file: &str, text: &str) -> Result<MissionSet, FormatError> {
    let r = Reader { file };
    let root: Value = serde_json::from_str(text).map_err(|e| FormatError {
        file: file.to_owned(),
        at: Location::Path(format!("line {} column {}", e.line(), e.column())),
        reason: format!("not JSON: {e}"),
    })?;
    match root.get("fileType").and_then(Value::as_str) {
        Some("Plan") => {}
        _ => return Err(r.err("fileType", "expected \"Plan\"")),
    }
    let mission = r.get(&root, "", "mission")?;
    let (hx, hy, hz) = r.point(
        r.get(mission, "mission", "plannedHomePosition")?,
        "mission.plannedHomePosition",
    )?;
    let mut set = MissionSet {
        mission: vec![Item::home(hx, hy, hz)],
        ..MissionSet::default()
    };
    let items = r.array(r.get(mission, "mission", "items")?, "mission.items")?;
    let mut jump_ids = Vec::new();
    for (i, v) in items.iter().enumerate() {
        let path = format!("mission.items[{i}]");
        match v.get("type").and_then(Value::as_str) {
            Some("SimpleItem") => {}
            Some("ComplexItem") => {
                return Err(r.err(&path, "a ComplexItem (survey, corridor scan, structure scan) is not supported: QGC can convert it to waypoints"));
            }
            _ => return Err(r.err(&join(&path, "type"), "expected \"SimpleItem\"")),
        }
        let command = r.int(
            r.get(v, &path, "command")?,
            &join(&path, "command"),
            u64::from(u16::MAX),
        )? as u16;
        let frame = r.int(r.get(v, &path, "frame")?, &join(&path, "frame"), 255)? as u8;
        let ppath = join(&path, "params");
        let params = r.array(r.get(v, &path, "params")?, &ppath)?;
        if params.len() != 7 {
            return Err(r.err(&ppath, format!("{} params, expected 7", params.len())));
        }
        let mut p = [0f64; 7];
        for (k, pv) in params.iter().enumerate() {
            p[k] = if pv.is_null() {
                f64::NAN
            } else {
                r.number(pv, &format!("{ppath}[{k}]"))?
            };
        }
        let global = super::is_global(frame);
        let scale = if global { 1e7 } else { 1.0 };
        let fixed = |v: f64, k: usize| -> Result<i32, FormatError> {
            let s = (v * scale).round();
            if s.is_finite() && s.abs() <= f64::from(i32::MAX) {
                Ok(s as i32)
            } else {
                Err(r.err(&format!("{ppath}[{k}]"), format!("{v} out of range")))
            }
        };
        let auto = match v.get("autoContinue") {
            None => true,
            Some(b) => b
                .as_bool()
                .ok_or_else(|| r.err(&join(&path, "autoContinue"), "expected a boolean"))?,
        };
        jump_ids.push(v.get("doJumpId").and_then(Value::as_u64));
        set.mission.push(Item {
            command,
            frame,
            params: [p[0] as f32, p[1] as f32, p[2] as f32, p[3] as f32],
            x: fixed(p[4], 4)?,
            y: fixed(p[5], 5)?,
            z: p[6] as f32,
            autocontinue: auto,
        });
    }
    // DO_JUMP: doJumpId → sequence number.
    for i in 1..set.mission.len() {
        if set.mission[i].command != cmd::DO_JUMP {
            continue;
        }
        let id = set.mission[i].params[0];
        let target = jump_ids
            .iter()
            .position(|j| j.is_some_and(|j| j as f32 == id));
        set.mission[i].params[0] = target.map_or(-1.0, |t| (t + 1) as f32);
    }
    check_list(MissionType::Mission, &set.mission).map_err(|e| {
        let seq = wpl::first_number_after_item(&e.why).unwrap_or(1).max(1);
        r.err(&format!("mission.items[{}]", seq - 1), e.why)
    })?;
    if let Some(fence) = root.get("geoFence") {
        read_fence(&r, fence, &mut set.fence)?;
    }
    if let Some(rally) = root.get("rallyPoints") {
        let pts = r.array(r.get(rally, "rallyPoints", "points")?, "rallyPoints.points")?;
        for (i, v) in pts.iter().enumerate() {
            let (x, y, z) = r.point(v, &format!("rallyPoints.points[{i}]"))?;
            set.rally.push(Item {
                command: cmd::NAV_RALLY_POINT,
                frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT as u8,
                params: [0.0; 4],
                x,
                y,
                z,
                autocontinue: true,
            });
        }
        check_list(MissionType::Rally, &set.rally)
            .map_err(|e| r.err("rallyPoints.points", e.why))?;
    }
    Ok(set)
}

fn read_fence(r: &Reader, fence: &Value, out: &mut Vec<Item>) -> Result<(), FormatError> {
    let item = |command: u16, p1: f32, (x, y, z): (i32, i32, f32)| Item {
        command,
        frame: MavFrame::MAV_FRAME_GLOBAL as u8,
        params: [p1, 0.0, 0.0, 0.0],
        x,
        y,
        z,
        autocontinue: true,
    };
    let inclusion = |v: &Value, path: &str| -> Result<bool, FormatError> {
        match v.get("inclusion") {
            None => Ok(true),
            Some(b) => b
                .as_bool()
                .ok_or_else(|| r.err(&join(path, "inclusion"), "expected a boolean")),
        }
    };
    if let Some(polys) = fence.get("polygons") {
        for (i, poly) in r.array(polys, "geoFence.polygons")?.iter().enumerate() {
            let path = format!("geoFence.polygons[{i}]");
            let incl = inclusion(poly, &path)?;
            let vpath = join(&path, "polygon");
            let verts = r.array(r.get(poly, &path, "polygon")?, &vpath)?;
            if verts.len() < 3 {
                return Err(r.err(&vpath, format!("{} vertices, at least 3", verts.len())));
            }
            let command = if incl {
                cmd::FENCE_POLYGON_INCLUSION
            } else {
                cmd::FENCE_POLYGON_EXCLUSION
            };
            for (k, v) in verts.iter().enumerate() {
                out.push(item(
                    command,
                    verts.len() as f32,
                    r.point(v, &format!("{vpath}[{k}]"))?,
                ));
            }
        }
    }
    if let Some(circles) = fence.get("circles") {
        for (i, c) in r.array(circles, "geoFence.circles")?.iter().enumerate() {
            let path = format!("geoFence.circles[{i}]");
            let incl = inclusion(c, &path)?;
            let cpath = join(&path, "circle");
            let circle = r.get(c, &path, "circle")?;
            let center = r.point(r.get(circle, &cpath, "center")?, &join(&cpath, "center"))?;
            let radius = r.number(r.get(circle, &cpath, "radius")?, &join(&cpath, "radius"))?;
            if !(radius > 0.0 && radius.is_finite()) {
                return Err(r.err(&join(&cpath, "radius"), format!("radius {radius} m")));
            }
            let command = if incl {
                cmd::FENCE_CIRCLE_INCLUSION
            } else {
                cmd::FENCE_CIRCLE_EXCLUSION
            };
            out.push(item(command, radius as f32, center));
        }
    }
    if let Some(ret) = fence.get("breachReturn") {
        out.push(item(
            cmd::FENCE_RETURN_POINT,
            0.0,
            r.point(ret, "geoFence.breachReturn")?,
        ));
    }
    check_list(MissionType::Fence, out).map_err(|e| r.err("geoFence", e.why))
}

fn deg(v: i32) -> f64 {
    f64::from(v) * 1e-7
}

fn param(v: f32) -> Value {
    if v.is_finite() {
        json!(f64::from(v))
    } else {
        Value::Null
    }
}

/// The `.plan` text of a set (QGC's layout, version 1 / mission 2 / geoFence 2 / rally 2).
pub fn write(set: &MissionSet) -> String {
    let home = set
        .mission
        .first()
        .copied()
        .unwrap_or(Item::home(0, 0, 0.0));
    let items: Vec<Value> = set
        .mission
        .iter()
        .enumerate()
        .skip(1)
        .map(|(seq, it)| {
            let scale = if super::is_global(it.frame) { 1e-7 } else { 1.0 };
            let mut p1 = it.params[0];
            if it.command == cmd::DO_JUMP {
                // sequence number → doJumpId (= seq: one id per item, in order).
                p1 = p1.round();
            }
            json!({
                "type": "SimpleItem",
                "command": it.command,
                "frame": it.frame,
                "autoContinue": it.autocontinue,
                "doJumpId": seq,
                "params": [param(p1), param(it.params[1]), param(it.params[2]), param(it.params[3]),
                           f64::from(it.x) * scale, f64::from(it.y) * scale, param(it.z)],
                "AMSLAltAboveTerrain": null,
                "Altitude": param(it.z),
                "AltitudeMode": if it.frame == MavFrame::MAV_FRAME_GLOBAL as u8 || it.frame == MavFrame::MAV_FRAME_GLOBAL_INT as u8 { 2 } else { 1 },
            })
        })
        .collect();
    let mut polygons = Vec::new();
    let mut circles = Vec::new();
    let mut breach = None;
    let mut i = 0;
    while i < set.fence.len() {
        let it = set.fence[i];
        match it.command {
            cmd::FENCE_POLYGON_INCLUSION | cmd::FENCE_POLYGON_EXCLUSION => {
                let n = (it.params[0] as usize).max(1);
                let verts: Vec<Value> = set.fence[i..(i + n).min(set.fence.len())]
                    .iter()
                    .map(|v| json!([deg(v.x), deg(v.y)]))
                    .collect();
                polygons.push(json!({"inclusion": it.command == cmd::FENCE_POLYGON_INCLUSION, "polygon": verts, "version": 1}));
                i += n;
                continue;
            }
            cmd::FENCE_CIRCLE_INCLUSION | cmd::FENCE_CIRCLE_EXCLUSION => circles.push(json!({
                "inclusion": it.command == cmd::FENCE_CIRCLE_INCLUSION,
                "circle": {"center": [deg(it.x), deg(it.y)], "radius": f64::from(it.params[0])},
                "version": 1,
            })),
            _ => breach = Some(json!([deg(it.x), deg(it.y), f64::from(it.z)])),
        }
        i += 1;
    }
    let mut fence = json!({"circles": circles, "polygons": polygons, "version": 2});
    if let Some(b) = breach {
        fence["breachReturn"] = b;
    }
    let rally: Vec<Value> = set
        .rally
        .iter()
        .map(|r| json!([deg(r.x), deg(r.y), f64::from(r.z)]))
        .collect();
    let root = json!({
        "fileType": "Plan",
        "groundStation": "Kestrel",
        "version": 1,
        "mission": {
            "version": 2,
            "firmwareType": 3,
            "vehicleType": 2,
            "cruiseSpeed": 15,
            "hoverSpeed": 5,
            "plannedHomePosition": [deg(home.x), deg(home.y), f64::from(home.z)],
            "items": items,
        },
        "geoFence": fence,
        "rallyPoints": {"points": rally, "version": 2},
    });
    let mut s = serde_json::to_string_pretty(&root).unwrap_or_default();
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = include_str!("../../../examples/missions/square.plan");

    #[test]
    fn the_example_round_trips_with_fence_and_rally() {
        let set = read("square.plan", EXAMPLE).unwrap();
        assert_eq!(set.mission.len(), 8);
        assert_eq!(set.mission[0].x, -353_632_610);
        assert!(set.mission[2].params[3].is_nan(), "null yaw is NaN");
        assert_eq!(set.fence.len(), 4, "a triangle and a circle");
        assert_eq!(set.rally.len(), 1);
        let again = read("again.plan", &write(&set)).unwrap();
        assert_eq!(again, set);
        // The same mission as the WPL example.
        let wpl = wpl::read(
            "w",
            include_str!("../../../examples/missions/square.waypoints"),
        )
        .unwrap();
        assert_eq!(wpl.len(), set.mission.len());
        for (a, b) in wpl.iter().zip(&set.mission).skip(1) {
            assert_eq!((a.command, a.x, a.y, a.z), (b.command, b.x, b.y, b.z));
        }
    }

    #[test]
    fn errors_give_the_json_path() {
        let bad = EXAMPLE.replacen("\"command\": 16", "\"command\": \"16\"", 1);
        let e = read("p.plan", &bad).unwrap_err();
        assert_eq!(
            e.at,
            Location::Path("mission.items[1].command".into()),
            "{e}"
        );
        let servo = EXAMPLE.replacen("\"command\": 178", "\"command\": 183", 1);
        let e = read("p.plan", &servo).unwrap_err();
        assert_eq!(e.at, Location::Path("mission.items[2]".into()), "{e}");
        assert!(
            read("p.plan", "{")
                .unwrap_err()
                .to_string()
                .starts_with("p.plan: line 1")
        );
        let two = EXAMPLE.replacen("[-35.3628, 149.1652],", "", 1);
        let e = read("p.plan", &two).unwrap_err();
        assert_eq!(
            e.at,
            Location::Path("geoFence.polygons[0].polygon".into()),
            "{e}"
        );
    }
}
