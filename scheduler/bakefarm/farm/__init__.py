"""The farm's domain layer, in the order a bake goes through it:

zone -> plan -> jobs (:mod:`.submit`, keyed by :mod:`.inputs`) -> worker (the C++ baker leases
them through the service) -> result check (:mod:`.verify`) -> slices -> assemble
(:mod:`.assemble`) -> check-in (:mod:`bakefarm.vcs.checkin`, for commit bakes).

The job queue and its state machine are :mod:`bakefarm.queue`; the HTTP service
(``bakefarm_service``) is a thin layer over both and is never imported from here.
"""
