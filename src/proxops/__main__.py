from proxops.cli import app

app(prog_name="proxops")
