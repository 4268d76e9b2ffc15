"""Many runs of one scenario, tabulated: every controller side by side (:mod:`.compare`, its
result :mod:`.comparison`) and one key swept over values (:mod:`.sweep`)."""
