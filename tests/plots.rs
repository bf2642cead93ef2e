//! Plot details a reader meets: readable ticks.

use armbond::harness::plot::tick;

#[test]
fn ticks_are_plain_decimals_in_the_everyday_range_and_scientific_outside() {
    // They read `3.000e0` and `-5.000e-1`.
    assert_eq!(tick(3.0), "3");
    assert_eq!(tick(-0.5), "-0.5");
    assert_eq!(tick(1.25), "1.25");
    assert_eq!(tick(2500.0), "2500");
    assert_eq!(tick(0.001), "0.001");
    assert_eq!(tick(0.0), "0");
    assert_eq!(tick(-0.0), "0");
    assert_eq!(tick(6e-12), "6.00e-12");
    assert_eq!(tick(1.5e5), "1.50e5");
    // At most 4 significant digits.
    assert_eq!(tick(1.23456), "1.235");
}
