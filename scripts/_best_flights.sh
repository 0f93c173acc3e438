# Sourced by scripts/study.sh and scripts/confirm.sh: best.pt's test flights in RUN/eval_best/.
#
# best.pt is often latest.pt's pilot (the periodic evaluation peaked at the end): its deterministic, seeded test
# flights are then latest.pt's, copied rather than flown again.

# same_pilot RUN: whether RUN/best.pt holds RUN/latest.pt's pilot (torchrl_vaenav.agent_io.same_policy)
same_pilot() {
    [[ -f "$1/best.pt" ]] && python -c "import sys
from torchrl_vaenav.agent_io import same_policy
sys.exit(0 if same_policy(sys.argv[1], sys.argv[2]) else 1)" "$1/best.pt" "$1/latest.pt" 2>/dev/null
}

# best_flights RUN SAME NAME FLIGHTS EVALUATE_ARGS...: RUN/eval_best/NAME.* unless they exist; a copy of
# RUN/eval/NAME.* where SAME is 1 and latest.pt was flown there, else `recipes/evaluate.py RUN/best.pt
# EVALUATE_ARGS... --flights FLIGHTS`
best_flights() {
    local dir=$1 same=$2 name=$3 flights=$4
    shift 4
    [[ -f "$dir/best.pt" && ! -f "$dir/eval_best/$name.csv" ]] || return 0
    if [[ $same == 1 && -f "$dir/eval/$name.csv" ]]; then
        echo "== $dir/best.pt holds latest.pt's pilot: its flights on $name are latest.pt's"
        mkdir -p "$dir/eval_best"
        { echo "best.pt holds the same pilot as latest.pt (equal actor and VAE weights): these are latest.pt's"
          echo "flights, copied from eval/."; echo; cat "$dir/eval/$name.md"; } > "$dir/eval_best/$name.md"
        local ext
        for ext in records.json ends.png csv; do  # the .csv last: it marks the evaluation done
            if [[ -f "$dir/eval/$name.$ext" ]]; then cp "$dir/eval/$name.$ext" "$dir/eval_best/$name.$ext"; fi
        done
    else
        echo "== evaluate $dir/best.pt on $name"
        python recipes/evaluate.py "$dir/best.pt" "$@" --flights "$flights" --out "$dir/eval_best" \
            || echo "!! evaluation of $dir/best.pt on $name failed"
    fi
}
