//! libFuzzer target `joints_csv`: the bytes go to the structure-aware target of the same name (structured/targets.rs),
//! whose parser must never panic and whose invariants must hold on whatever it accepts.
#![no_main]

#[path = "../structured/mod.rs"]
#[allow(dead_code)]
mod structured;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Some(target) = structured::target("joints_csv") {
        (target.execute)(data);
    }
});
