ESFP_HPSTM_BATCH=32 ESFP_HPSTM_MODEL=hpstm.onnx esfp eval --split test --profile blazepose --methods savgol,hpstm --threads 1 --json a_test_blazepose.json
