"""Evaluation: chunk policy x execution wrapper x MoveBench env x seeds, into results files (SPEC §7).

=====================  ==========================================================
module                 holds
=====================  ==========================================================
``spec``               :class:`EvalSpec` and the parsers of its string fields
``snapshot``           the observation :class:`Snapshot` read from an env
``checker``            :class:`ChunkChecker`: limits of every executed chunk
``episode``            :func:`run_episode`: the one episode loop
``worker``             :class:`EpisodeWorker` and the factories of policy, env, wrapper
``executors``          local processes or Ray actors running episodes
``runner``             :func:`run_eval` (write a results folder), :func:`load_results`
``results``            episode keys, records and the append-only results files
``rollout``            open-loop success on seeds 0..N-1 (``movebench train --eval-envs``)
=====================  ==========================================================

Dependencies inside the package point one way:
``runner -> executors -> worker -> episode -> checker, snapshot, spec -> results``.
"""
