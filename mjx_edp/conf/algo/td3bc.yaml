name: td3bc
