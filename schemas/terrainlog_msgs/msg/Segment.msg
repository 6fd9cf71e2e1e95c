# One segment of a log: a contact (stance) phase, a distance patch or a time window.
# Indices are half-open [start_index, end_index) on the log's common clock.
string segment_id
string kind
string member          # leg or wheel for contacts, empty otherwise
uint64 start_index
uint64 end_index
int64 start_ns
int64 end_ns           # time of the last sample
float64 start_m        # travelled distance, NaN where the log has none
float64 end_m
string label           # source label, empty where none
float64 purity         # share of the segment's samples that carry the label, NaN where none
string params          # the segmentation spec as canonical JSON
