"""flex_instrument_sim: a virtual plant of a flexible endoscopic instrument in an access channel."""
