ESFP_HPSTM_BATCH=32 ESFP_HPSTM_MODEL=hpstm-bodies-prior.onnx esfp eval --split test --profile complex --methods savgol,hpstm --threads 2 --json d_prior_test_complex.json
