name: family_mismatch
experts: [ga, {name: gf, model: gb_flow}]
