//! The TOML training configuration loader, and the world configuration a trace header
//! carries: any text gives a configuration or an error naming the file. A configuration that
//! loads must also validate and survive its own round trip (what a checkpoint records is what
//! a resume reads).
#![no_main]

use autotelic::learn::train::config::TrainConfig;
use autotelic::sim::world::WorldConfig;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(config) = TrainConfig::from_toml(text, "fuzz.toml") {
        config
            .validate("fuzz.toml")
            .expect("a loaded config validates");
        let again = TrainConfig::from_recorded_toml(&config.to_toml(), "fuzz.toml")
            .expect("a loaded config reloads from its own TOML");
        assert_eq!(again, config, "the TOML round trip changed the config");
    }
    let _ = TrainConfig::from_recorded_toml(text, "fuzz.toml");
    if let Ok(world) = WorldConfig::from_recorded_json(text) {
        let _ = world.validate();
    }
});
