"""Stage 0 and stage 1, and the policy: the compact VLM, its trainer (notebook 05).

    tokenizer      the word-level tokenizer with the ChatML template and InternVL's image tokens
    model          the compact InternVLForConditionalGeneration: built from a config or loaded
    chat           conversations as the model reads them: template, image, history, labels
    examples       training examples of both stages; collate: their batches
    pretrain_data  stage 0's corpus: captions and commonsense QA (no navigation)
    trainer        ConfidenceWeightedTrainer, the paper's w(c)-weighted loss (transformers.Trainer)
    run            one Trainer run: arguments, checkpoints, resume, a deterministic log
    stages         the `pretrain` and `finetune` stages; leakage: the C05 guard
    policy         the batched multi-turn policy with the KV cache; closed_loop: playing episodes
    decoding       the policy's rows: the model's own forward, or a preallocated-cache fast path
    learnability   how predictable the action label is from what the policy sees (issue 12, §0)
    handwritten    a hand-written observation-only policy, the yardstick
    reactive_study §0's second route: imitating a demonstrator whose reason the policy can see
    reactive_vlm   the same route with the VLM: the `reactive-finetune` stage
    behaviour      a closed-loop run against the truth the policy never sees

Importing a module here loads torch (the package itself does not).
"""
