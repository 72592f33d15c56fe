name: schedule_mismatch
experts: [ga, glin]
