// SPDX-License-Identifier: GPL-3.0-or-later
// Walker's Flamenco 3 job type: one task per bake of a Walker job file.
//
// `python scripts/bake_cli.py batch JOBS.toml --flamenco-job job.json` checks the job file and writes the
// Manager's job submission; its settings carry each bake's bake_cli.py arguments (`bakes`, JSON) and the
// path of bake_cli.py on the workers (`cli`). Each task runs
//   {blender} -b --disable-autoexec --python CLI -- --blend IN --out OUT ...
// so no Python in a .blend runs: Blender's auto-exec is off, and bake_cli.py opens --blend with
// use_scripts=False too. The Manager's {blenderArgs} is not used: its default, "-b -y", turns auto-exec on.

const JOB_TYPE = {
    label: "Walker Bake",
    description: "Bake Walker walks, one task per bake of a checked Walker job file",
    settings: [
        {
            key: "bakes",
            type: "string",
            required: true,
            visible: "hidden",
            description: "JSON list of {name, args}: each bake's bake_cli.py arguments",
        },
        {
            key: "cli",
            type: "string",
            subtype: "file_path",
            required: true,
            visible: "submission",
            description: "scripts/bake_cli.py as the workers see it",
        },
    ],
};

function bakeArgs(cli, args) {
    return ["--disable-autoexec", "--python", cli, "--"].concat(args);
}

function compileJob(job) {
    const settings = job.settings;
    const bakes = JSON.parse(settings.bakes);
    if (!Array.isArray(bakes) || bakes.length === 0) {
        throw "setting 'bakes' must be a non-empty JSON list of {name, args}";
    }
    for (const bake of bakes) {
        const task = author.Task(bake.name, "blender");
        task.addCommand(author.Command("blender-render", {
            exe: "{blender}",
            exeArgs: "-b",
            argsBefore: [],
            blendfile: "",
            args: bakeArgs(settings.cli, bake.args),
        }));
        job.addTask(task);
    }
}
