"""The stages of :class:`fayet_ros.preprocess.preprocessor.Preprocessor`, each usable and testable
alone.

In the order a sample goes through them (one module each; imports go one way only: a stage
imports :mod:`.records`, :mod:`.stats` and :mod:`fayet_ros.core.fayet` at most, :mod:`.poses` also
:mod:`.derivatives`; nothing here imports :mod:`fayet_ros.preprocess.preprocessor`):

1. :mod:`.validate` — arrays of one push: zero stamps, non-finite values, zero quaternions
   rejected; quaternions normalised
2. :mod:`.epochs` — each stream's time frame: a jump back in time (confirmed by agreeing
   stamps) starts a new epoch, a lone far stamp is an outlier
3. :mod:`.reorder` — hold samples for the latency, release them sorted, reject late ones
   and duplicates; :mod:`.gaps` — the gaps of each stream's released stamps (messages that
   never came)
4. :mod:`.spikes` — the wrench spike gate: a sample that departs from both sides of its
   neighbourhood is a spike, a step (an abrupt change of acceleration) is not
5. :mod:`.poses` — pose runs: nominal interval, one or two missing poses filled, split at
   dropouts; :mod:`.derivatives` — stencil second derivatives and ``Psi`` averaged over
   each pose's window
6. :mod:`.align` — the wrench averaged over the same windows, ``Gamma``
7. :mod:`.fir` — the same low-pass on both sides, whole windows of unbroken runs only

:mod:`.records` holds the arrays passed between stages (named fields, one dataclass per
kind of sample) and :mod:`.stats` the median. Time inside the stages is float seconds
relative to the recording's first stamp; integer nanoseconds live at the edges
(:mod:`.validate`, :mod:`.epochs`, :mod:`.reorder`, and the Preprocessor's output).

Numpy only: part of the ROS-free core.
"""
