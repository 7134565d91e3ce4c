//! Writing events back as a scenario file: what a live session did, replayable
//! with `--scenario`.

use super::*;

/// The scenario file of `events` (with `seed`, if given): each event with
/// only the keys its action reads, so [`parse`] takes the text back.
pub fn write(seed: Option<u64>, events: &[Event]) -> String {
    let keys: Vec<EventKeys> = events.iter().map(EventKeys::from).collect();
    write_keys(seed, &keys)
}

/// [`write`] for events as written (the live interface's, before they are
/// checked): each with only the keys its action reads.
pub fn write_keys(seed: Option<u64>, events: &[EventKeys]) -> String {
    let mut file = toml::Table::new();
    if let Some(s) = seed {
        // TOML integers are i64; a seed past that cannot be written as given.
        file.insert("seed".into(), toml::Value::Integer(s as i64));
    }
    let tables: Vec<toml::Value> = events
        .iter()
        .map(|e| {
            let mut t = match toml::Value::try_from(e) {
                Ok(toml::Value::Table(t)) => t,
                _ => unreachable!("an event is a table of finite numbers and strings"),
            };
            t.retain(|k, v| build::belongs(e.action, k) && !(k == "inert" && v.as_bool() == Some(false)));
            toml::Value::Table(t)
        })
        .collect();
    file.insert("event".into(), toml::Value::Array(tables));
    let mut text = String::from("# What a person did in `swarm sim --serve`, each at the tick it took effect.\n");
    text.push_str(&toml::to_string(&file).expect("a scenario serialises"));
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_events_read_back_the_same() {
        let src = r###"
seed = 4
[[event]]
at = 0.30000000000000004
action = "kill"
count = 3
select = "region"
region = [-1.0, -2.0, 3.5, 4.0]
[[event]]
at = 1.0
action = "shape"
grid = ["##.", ".##"]
[[event]]
at = 1.25
action = "reference"
trajectory = { kind = "fixed", position = [1.0, 2.0], heading = 0.5 }
[[event]]
at = 2.0
action = "partition"
line = [0.0, -5.0, 0.0, 5.0]
duration = 3.0
[[event]]
at = 2.5
action = "host"
host = 2
fault = "delay"
duration = 1.0
delay_ms = 25
[[event]]
at = 2.75
action = "host"
host = 1
fault = "kill"
[[event]]
name = "x"
when = { metric = "entering", at_least = 0.9, for = 1.0 }
action = "add"
count = 2
place = "edge"
"###;
        let bounds = Bounds { robots: 10, max_robots: 20, shapes: 1, duration: 100.0 };
        let a = parse(Path::new("a.toml"), src, &bounds).unwrap();
        let text = write(a.seed, &a.events);
        let b = parse(Path::new("b.toml"), &text, &bounds).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(a.events, b.events, "{text}");
        assert_eq!(b.seed, Some(4));
        let Trigger::At(at) = b.events[0].trigger else { panic!("{:?}", b.events[0]) };
        assert_eq!(at.to_bits(), 0.30000000000000004f64.to_bits());
    }
}
