//! Runs every cross-target case as a host test.

macro_rules! host_cases {
    ($($name:ident),* $(,)?) => {
        $(
            #[test]
            fn $name() {
                if stringify!($name) == "int8_numbers_match_the_host" {
                    // Says what to pin when the integer maths changes on purpose.
                    let fnv = isa_tests::cases::int8_numbers_fnv().unwrap();
                    assert_eq!(fnv, isa_tests::cases::INT8_NUMBERS_FNV, "host FNV {fnv:#010x}");
                }
                if stringify!($name) == "int8_numbers_3m_match_the_host" {
                    let fnv = isa_tests::cases::int8_numbers_fnv_3m().unwrap();
                    assert_eq!(fnv, isa_tests::cases::INT8_NUMBERS_3M_FNV, "host FNV {fnv:#010x}");
                }
                if stringify!($name) == "policy_numbers_3m_match_the_host" {
                    let fnv = isa_tests::cases::f32_numbers_fnv_3m().unwrap();
                    assert_eq!(fnv, isa_tests::cases::POLICY_NUMBERS_3M_FNV, "host FNV {fnv:#010x}");
                }
                isa_tests::cases::$name().unwrap();
            }
        )*

        /// The host list and the crate's `ALL` table name the same cases.
        #[test]
        fn every_case_runs_on_the_host() {
            let host = [$(stringify!($name)),*];
            let all: Vec<&str> = isa_tests::ALL.iter().map(|(n, _)| *n).collect();
            assert_eq!(host.to_vec(), all);
        }
    };
}

host_cases!(
    rng_reference_stream,
    dim_set_algebra,
    scopes_of_shooting_table,
    navigation_scripted_solve,
    shooting_needs_height,
    mi_matches_sklearn,
    conditioned_score_is_a_ratio_of_sums,
    segment_distance_and_credit,
    visit_counter_is_exact_until_full,
    goal_buffer_set_and_eviction,
    policy_decisions_match_the_host,
    skirmish_3m_snapshot,
    policy_numbers_match_the_host,
    policy_numbers_3m_match_the_host,
    scripted_teams_play_as_on_the_host,
    int8_numbers_match_the_host,
    int8_numbers_3m_match_the_host,
);
