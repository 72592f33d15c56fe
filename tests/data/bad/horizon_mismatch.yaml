name: horizon_mismatch
experts: [ga, gh16]
