try:
    from cli.main import main
except KeyboardInterrupt:  # Ctrl-C while Python loads the CLI: exit as Ctrl-C does, without a traceback
    raise SystemExit(130) from None

main()
