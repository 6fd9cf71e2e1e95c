# About one second of samples of one canonical channel, on the log's common clock.
# Sample i of the block lies at clock index first_index + i; its time is
# clock_start_ns + round((first_index + i) * 1e9 / rate_hz).
int64 clock_start_ns
float64 rate_hz
uint64 first_index
uint32 sample_count
# Field names (e.g. left.linear_speed) and their SI units, one entry per field.
string[] fields
string[] units
# Field-major values: values[f * sample_count + i] is field f at sample i.
# Invalid samples hold NaN.
float64[] values
# One flag per sample: 1 valid, 0 invalid (inside a gap, outside the source's span, dropped).
uint8[] valid
