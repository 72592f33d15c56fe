plugin: abi_major_mismatch
