"""Offline evaluation of the cueing, beside the 10 ms chain and never on it: cue metrics
(:mod:`.metrics`), vestibular perception models (:mod:`.perception`), the objective motion cueing
test (:mod:`.omct`), the full-preview optimum (:mod:`.optimum`) and the built-in flights
(:mod:`.scenarios`)."""
