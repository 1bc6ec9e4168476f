"""Learning core: GMM by EM (:mod:`.gmm`), GMR with covariances (:mod:`.gmr`), choice of K (:mod:`.selection`)."""
